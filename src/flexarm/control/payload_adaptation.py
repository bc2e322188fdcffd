r"""The feedforward moved onto the identified payload's plan (issue 23, item 2): a plan
per payload of the identification's family, interpolated at the estimate by the compiled
block.

**What has to change.**  The servo holds the hub on the sine at any payload of the range,
and the beam's periodic orbit is its response to that exact sine, so the orbit needs no
new feedforward.  What leaves an off-nominal beam ringing about it (14 mm at 0.15 kg,
171 mm at 0.25 kg, undamped: docs/rig.md) is the start, planned to land the *nominal*
beam on its orbit.  So the hub path must change before the beam reaches the orbit, and
the torque all along.

**The plan of one payload m** (:func:`payload_plans`):

* before the switch t_a, the nominal path's exact inverse dynamics on m's own beam
  (the torque that payload needs on the path the hub follows);
* at t_a, m's beam state on that path, and on [t_a, t_b] the least-jerk change of the
  nominal path that lands that beam on m's own periodic orbit at t_b
  (:func:`flexarm.control.transition.plan_transition` with ``starts``, the nominal path
  its base);
* after t_b the exact sine, on m's orbit.

The controller's tables change by the plan's torque and reference measurement less the
nominal ones.  Before the switch the interpolation weights follow the estimate at every
sample; at t_a they are latched and the identifier stops (its family follows the nominal
path, which the hub then leaves).

**Rules.**  t_a = t_join / 2 (0.5 s for the paper's sine: the estimate is within 0.2 %
by 0.25 s), t_b = t_a + one period (the gentlest landing a period allows).  The members
are the identification family's payloads refined :data:`REFINEMENT` times (3.125 g for
Table I); between them, Lagrange over up to :data:`STENCIL` consecutive members
(measured on 0.15625 kg: linear interpolation at 12.5 g left 0.63 mm where the exact
plan leaves 0.09 mm, cubic 0.10 mm, ``examples/payload_adaptation_study.py``; cubic at
12.5 g still left 0.87 mm at 0.22 kg, near the resonance, and 0.096 mm at 3.125 g).

**The internal resonance.**  Near a k:1 internal resonance of the orbit (3:1 near 0.24 kg
for Table I) the orbit moves fast with the payload (20 mm per gram at 0.25 kg) and Newton
finds none at some payloads.  The members are split into segments where the first mode's
:func:`rotation_number` crosses an integer, and, next to such a crossing, where the orbit
between two members is not found; no interpolation crosses a segment
(:func:`stencil`), and an estimate between segments is not adapted.

**Stability.**  The adaptation scales columns of the loop's exogenous tables; the feedback
is the nominal servo's, unchanged.  The loop is therefore stable for every frozen
estimate exactly where the fixed loop is (``tests/test_payload_adaptation.py``: n = 2, 4
and 8 plants over the range).

**Measured** on ``rig_sine`` (docs/rig.md, "Adapting to the payload"): hub 0.00015-0.00023
deg and tip vibration about the plant's own orbit 0.004-0.097 mm over [4, 6] s from 0.15
to 0.225 kg, 0.1001 mm at 0.25 kg, against 0.0004-0.0022 deg and 3-171 mm identifying
only; 0.67-0.86 mm at 0.23-0.235 kg, next to the resonance, and not adapted in the band
between segments (0.24-0.245 kg).  Not followed: a payload that changes after the switch
(a capture).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..errors import DesignError
from . import feedforward as ff
from . import kernel as ck
from . import payload
from . import transition as tr
from .analysis import clamped_frequencies

__all__ = ["PayloadPlans", "payload_plans", "stencil", "MAX_MEMBERS", "STENCIL", "REFINEMENT",
           "MAX_REFINEMENT", "EXTRAPOLATION", "rotation_number"]

#: the most members a controller's plans may have (the compiled block's slots)
MAX_MEMBERS = ck.AD_MAX
#: members per interpolation (Lagrange, cubic)
STENCIL = ck.AD_STENCIL
#: how far past a segment's end member, next to another segment, an estimate is still
#: that segment's (a fraction of the spacing there)
EXTRAPOLATION = ck.AD_EXTRAPOLATION
#: the plans' members: the identification family's spacing divided by this (measured
#: between members, at 0.22 kg: 0.87 mm of tip vibration at the family's 12.5 g, 0.16 mm
#: at 6.25 g, 0.096 mm at 3.125 g; at the members themselves 0.03 mm)
REFINEMENT = 4
#: the finest grid the compiled block's member slots allow for the identification family
MAX_REFINEMENT = (MAX_MEMBERS - 1) // (payload.FAMILY_SIZE - 1)
#: threads that design members at once (the machines have two cores)
WORKERS = 2


@dataclass
class PayloadPlans:
    """Per member j: payload ``masses[j]`` (kg), ``segments[j]`` (members of one segment
    interpolate together), the change of the torque table ``dtau[:, j]`` (N m, rows of the
    controller's torque table) and of the reference measurement ``dz[:, j, :]`` against
    the nominal tables: before the switch sample ``k_switch`` the member's torque on the
    nominal path, from it the member's own plan.  ``design_range``: the payloads the
    design holds; an estimate outside it (the identifier's out-of-range test) is not
    adapted."""

    masses: np.ndarray
    segments: np.ndarray
    dtau: np.ndarray
    dz: np.ndarray
    k_switch: int
    t_land: float
    design_range: tuple
    info: dict = field(default_factory=dict)


def stencil(masses, segments, m):
    """(first member, Lagrange weights) of the interpolation at payload m: up to
    :data:`STENCIL` consecutive members of the segment that holds m, centred on m's
    interval as the segment allows.  A segment holds its span and, beyond an end member
    next to another segment, :data:`EXTRAPOLATION` of the spacing there (an estimate
    within its error of that member); None where no segment holds m.  The compiled
    block's own rule (:func:`flexarm.control.kernel.adapt_stencil`)."""
    w = np.zeros(STENCIL)
    j0, count = ck.adapt_stencil(np.asarray(masses, float), np.asarray(segments, float),
                                 float(m), w)
    return None if count == 0 else (int(j0), w[:count].copy())


def _map(f, items):
    """[f(x) for x in items] on WORKERS threads: the members are independent, and their
    beam integrations (the compiled kernels) release the GIL."""
    with ThreadPoolExecutor(max_workers=max(1, min(WORKERS, os.cpu_count() or 1))) as pool:
        return list(pool.map(f, items))


def _orbit(model, sine, m):
    try:
        return ff.periodic_orbit(model.with_params(tip_mass=float(m)), sine)
    except DesignError:
        return None


def rotation_number(orbit, omega_clamped) -> float:
    """The first beam mode's Floquet frequency on the orbit over the sine's frequency:
    the angle of its multiplier pair (the monodromy's eigenvector on the first mode),
    unwrapped by the mode's hub-held frequency at rest ``omega_clamped``.  An integer is a
    k:1 internal resonance of the orbit."""
    n = orbit.z0.size // 2
    lam, vec = np.linalg.eig(orbit.monodromy)
    weight = np.abs(vec[0]) + np.abs(vec[n]) / omega_clamped
    phi = abs(float(np.angle(lam[int(np.argmax(weight))]))) / (2.0 * math.pi)
    rho0 = omega_clamped * orbit.period / (2.0 * math.pi)
    k = math.floor(rho0)
    cands = [k - 1 + phi, k - phi, k + phi, k + 1 - phi, k + 1 + phi]
    return float(min(cands, key=lambda c: abs(c - rho0)))


def _members(model, sine, masses, omega_clamped):
    """(masses, segments, orbits, rotation numbers) of the plans (module docstring): the
    members with an orbit whose neighbours have one too, in segments.  A segment ends at
    a member left out, where the first mode's rotation number crosses an integer between
    two members (a k:1 internal resonance lies between them), and, next to such a crossing
    (the crossing's interval and one each side), where the midpoint between two members
    has no orbit."""
    orbits = _map(lambda m: _orbit(model, sine, m), masses)
    rho = [None if o is None else rotation_number(o, w)
           for o, w in zip(orbits, omega_clamped, strict=True)]
    J = len(masses)
    crossing = [j for j in range(1, J) if rho[j] is not None and rho[j - 1] is not None
                and math.floor(rho[j]) != math.floor(rho[j - 1])]
    near = {i for j in crossing for i in (j - 1, j, j + 1) if 1 <= i < J}
    breaks = set(crossing)
    checks = [j for j in sorted(near - breaks)
              if orbits[j] is not None and orbits[j - 1] is not None]
    mids = _map(lambda j: _orbit(model, sine, 0.5 * (masses[j - 1] + masses[j])), checks)
    breaks |= {j for j, o in zip(checks, mids, strict=True) if o is None}
    # a member next to one without an orbit sits at a fold of the orbit's branch, where
    # the orbit moves without bound with the payload: it is left out (measured at 0.25 kg:
    # with 0.246875 kg in the stencil 0.12 mm of tip vibration)
    usable = [o is not None and (j == 0 or orbits[j - 1] is not None)
              and (j == J - 1 or orbits[j + 1] is not None) for j, o in enumerate(orbits)]
    out, seg = [], 0
    for j in range(J):
        if j > 0 and (j in breaks or not usable[j] or not usable[j - 1]):
            seg += 1
        if usable[j]:
            out.append((float(masses[j]), seg, orbits[j], rho[j]))
    return (np.array([x[0] for x in out]), np.array([x[1] for x in out], np.int64),
            [x[2] for x in out], [x[3] for x in out])


def payload_plans(model, path, sine, masses, tau0, zref0, sensors, t_switch, t_land,
                  sample_time, design_range, delay=0, torque_limit=None, margin=0.0,
                  drive=None) -> PayloadPlans:
    """The plans of the payloads ``masses`` (module docstring) against the nominal
    tables of the hub ``path`` onto the ``sine``: ``tau0`` the plan's torque table
    before a computation ``delay`` shifts it, ``zref0`` its reference measurement (the
    same rows).  The plans' tables have the rows of the controller's torque table,
    ``rows - delay``."""
    Ts = float(sample_time)
    sine = ff.path_from_reference(sine)
    masses = np.asarray(masses, float)
    if masses.size > MAX_MEMBERS:
        raise DesignError(f"payload adaptation: {masses.size} members, more than "
                          f"{MAX_MEMBERS}")
    rows = tau0.size
    ka = round(t_switch / Ts)
    if not 0 < ka < rows:
        raise DesignError(f"payload adaptation: the switch at {t_switch:g} s is outside the "
                          f"tables' {rows * Ts:g} s")
    w1 = [float(clamped_frequencies(model.with_params(tip_mass=float(m)))[0]) for m in masses]
    masses, segments, orbits, rho = _members(model, sine, masses, w1)
    P = round(sine.period / Ts)
    # the tables from the switch to one period after the landing; past that both the
    # member's and the nominal tables are periodic (each beam on its orbit), so the
    # change repeats its last period
    k_end = min(rows, round(t_land / Ts) + P)
    def member(j):
        mj = model.with_params(tip_mass=float(masses[j]))
        nd = mj.n_modes + 2
        pre = ff.inverse_dynamics(mj, path, t_switch + Ts, Ts, torque_limit=None, drive=drive)
        xa = pre.x[ka]
        za = np.concatenate([xa[2:nd], xa[nd + 2:]])
        # the nominal path is the base, and the correction that lands this member's
        # beam is the least-jerk change of it: a Hermite base between the start's
        # middle and the sine would swing the hub 24 deg off the nominal path
        lin = tr.linear_transition([mj], path, sine, t_switch, t_land, base=path,
                                   starts=[za])
        plan = tr.plan_transition([mj], path, sine, t_switch, t_land,
                                  [orbits[j].state(t_land)],
                                  f"onto the orbit of {masses[j]:g} kg", linear=lin,
                                  starts=[za])
        tab = ff.inverse_dynamics(mj, plan.path, (k_end - ka) * Ts, Ts, z0=za, t0=t_switch,
                                  torque_limit=torque_limit, margin=margin, drive=drive)
        # before the switch the nominal path on the member's own beam, then its plan;
        # past one period after the landing the change repeats
        d_tau = np.zeros(rows)
        d_z = np.zeros((rows, zref0.shape[1]))
        d_tau[:ka] = pre.tau[:ka] - tau0[:ka]
        d_z[:ka] = pre.for_controller(sensors, mj).z[:ka] - zref0[:ka]
        d_tau[ka:k_end] = tab.tau - tau0[ka:k_end]
        d_z[ka:k_end] = tab.for_controller(sensors, mj).z - zref0[ka:k_end]
        rep = k_end - P + (np.arange(k_end, rows) - k_end) % P
        d_tau[k_end:], d_z[k_end:] = d_tau[rep], d_z[rep]
        return d_tau, d_z, plan.iterations

    done = _map(member, range(masses.size))
    dtau = np.column_stack([d[0] for d in done])
    dz = np.stack([d[1] for d in done], axis=1)
    iterations = [d[2] for d in done]
    # the rows of the controller's torque table: with a computation delay it is read one
    # sample ahead (rows - delay of them), and the reference's change rides in its columns
    dtau, dz = dtau[delay:], dz[:rows - delay]
    info = {"members_kg": [float(m) for m in masses],
            "segments": [int(s) for s in segments],
            "rotation_numbers": [float(r) for r in rho],
            "switch_s": float(t_switch), "land_s": float(t_land),
            "plan_iterations": iterations}
    return PayloadPlans(masses, np.asarray(segments, np.int64), dtau, dz, ka, float(t_land),
                        (float(design_range[0]), float(design_range[1])), info)
