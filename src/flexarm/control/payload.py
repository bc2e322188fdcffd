r"""Online payload identification from the rig's beam sensors (issue 23, item 1): output
error against a family of beams under the plan's hub path.

**The idea.**  The rig controllers hold the hub on its planned path: 0.0002-0.003 deg
on the sine at 0.15-0.25 kg, against a path that swings 2 rad.  The beam's response to a
known hub motion depends on the payload, and the root strain gauge and the tip
accelerometer read that response.  So each payload m of the design range predicts what
those two sensors read, sample by sample: the beam of payload m under the nominal plan's
hub path, from rest, on the controller's own nonlinear model
(:class:`flexarm.control.feedforward.HubDrivenBeam`).  The identifier compares the
readings with that family.

**The family** (:func:`payload_family`): the predictions :math:`\hat z(t_k; m_j)` at
every sample for payloads :math:`m_1 < \dots < m_J` spanning the range (by default the
range's ends and FAMILY_SIZE - 2 points between, uniform).  Between two members the
prediction is interpolated linearly in m.

**The estimator** (:class:`PayloadIdentifier`): recursive least squares on the one
parameter m, Gauss-Newton on the family's bracket around the current estimate.  Per
sample and channel c (strain, accelerometer), with :math:`S = (\hat z_{j+1} - \hat
z_j)/(m_{j+1} - m_j)` the bracket's sensitivity and :math:`\sigma_c` the channel's
measurement error,

.. math::

    r = (z_c - \hat z_j - (\hat m - m_j) S) / \sigma_c, \quad h = S / \sigma_c, \quad
    K = P h / (\lambda + h^2 P), \quad \hat m \mathrel{+}= K r, \quad
    P = (P - K h P) / \lambda .

:math:`\sqrt P` is the estimate's standard deviation, in the units of the measurement
errors.  The estimate is kept inside the family's range; one that would leave it is
reported (:attr:`PayloadIdentifier.out_of_range`), not extrapolated.

**In the rig controller** (``RigRules.identify_payload``): the family goes into the
torque table's columns, and the compiled block runs this estimator operation for
operation (:func:`flexarm.control.kernel.payload_update`), in flexarm's loop and in
``step(t, z)``.

**What it assumes.**  The payload has been there since the plan started from rest, and
the hub follows the plan: the servo holds it so over the range, the LQG does not (at
0.24 kg its hub error left the estimate 4 % off; docs/rig.md).  A payload that changes
during the run (a capture, :mod:`flexarm.arm.capture`) leaves the family's beams, which
all started from rest with their own payload.  Detecting that and restarting the family
from the beam's state is the next step.

**Measured** (`rig_sine`, n = 2, elastica, the rig's sensors at their defaults, E(t)
on; the controller's model 0.2 kg): the plant's payload from the first second within
0.2 % at 0.16, 0.21 and 0.24 kg (``tests/test_payload.py``).  A fit over a longer window
drifts (1.3 % over 3 s), because the family's linear interpolation in m loses accuracy
as the members' phases part; hence the forgetting (:data:`MEMORY`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..arm import outputs
from ..errors import ConfigError
from . import feedforward as ff
from .kernel import payload_outside, payload_std

__all__ = ["PayloadFamily", "payload_family", "PayloadIdentifier", "identify_payload",
           "FAMILY_SIZE", "MEMORY"]

#: payloads in the family by default, uniform over the design range widened by
#: FAMILY_MARGIN of its span on each side (a spacing of 1/8 of the range: the linear
#: interpolation between members then errs by ~0.1 % of the payload over a second)
FAMILY_SIZE = 13
FAMILY_MARGIN = 0.25
#: s: the estimator's memory (exponential forgetting), one period of the paper's sine
MEMORY = 1.0
#: the beam channels the identifier reads
CHANNELS = ("strain_gauge", "accelerometer")


@dataclass(frozen=True)
class PayloadFamily:
    """Predicted beam-sensor readings along a plan for a family of payloads.

    ``masses`` (J,) increasing, kg; ``t`` (N,) the sample times, s; ``z`` (J, N, 2) the
    predicted (root strain, tip acceleration); ``channels``: the indices of those two
    channels in the sensor set; ``sigma`` (2,): their measurement errors (standard
    deviations, from the sensors' noise and resolution); ``design_range``: the payloads
    the design holds (kg; default the masses' span), inside which an estimate is in
    range."""

    masses: np.ndarray
    t: np.ndarray
    z: np.ndarray
    channels: tuple
    sigma: np.ndarray
    design_range: tuple | None = None

    def __post_init__(self):
        m = np.asarray(self.masses, float)
        if m.ndim != 1 or m.size < 2 or not np.all(np.diff(m) > 0) \
                or not np.allclose(np.diff(m), self.spacing, rtol=1e-9, atol=0.0):
            raise ConfigError("payload family: the masses must be at least two, increasing, "
                              f"uniformly spaced (given {list(m)})")
        if self.z.shape != (m.size, np.size(self.t), 2):
            raise ConfigError(f"payload family: the predictions have shape {self.z.shape}, "
                              f"expected ({m.size}, {np.size(self.t)}, 2)")


    @property
    def spacing(self) -> float:
        """The members' spacing, kg (uniform: the estimator finds a bracket by it)."""
        m = self.masses
        return float((m[-1] - m[0]) / (len(m) - 1))


def _channels(sensors):
    kinds = [c.kind for c in getattr(sensors, "channels", ())]
    missing = [k for k in CHANNELS if k not in kinds]
    if missing:
        raise ConfigError(f"payload identification reads the strain gauge and the "
                          f"accelerometer; the sensors have no {missing[0]}")
    idx = tuple(kinds.index(k) for k in CHANNELS)
    sigma = np.array([math.sqrt(sensors.channels[i].variance) for i in idx])
    return idx, sigma


def _tip_accelerations(model, x, ddth, ddq):
    """The accelerometer's reading along a planned trajectory (rows of x, with the hub's
    and the modes' accelerations): ``Link.tip_normal_acceleration`` on all rows at once
    for the elastica, row by row otherwise."""
    nd = model.n_modes + 2
    q, dth, dq = x[:, 2:nd], x[:, nd + 1], x[:, nd + 2:]
    link = model.link
    if model.nonlinearity != "elastica":
        return np.array([link.tip_normal_acceleration(q[i], dth[i], dq[i], ddth[i], ddq[i])
                         for i in range(x.shape[0])])
    Q = link.quadrature
    d = q @ Q.slopes.T - (q @ model.modes.tip_slope)[:, None]
    om = dth[:, None] + dq @ Q.slopes.T
    dom = ddth[:, None] + ddq @ Q.slopes.T
    lin = model.params.length * ddth + ddq @ model.modes.tip
    return lin + (dom * (np.cos(d) - 1.0) - om * om * np.sin(d)) @ Q.w


def payload_family(model, path, duration: float, sample_time: float, sensors,
                   masses=None, payload_range=None) -> PayloadFamily:
    """The family of predictions (module docstring) of the beam sensors along the hub
    ``path`` (a planned path, :mod:`flexarm.control.feedforward`) for ``duration`` s.

    ``masses``: the family's payloads (kg); by default FAMILY_SIZE uniform over
    ``payload_range`` (the design's, e.g. ``RigRules.for_model(model).payload_range``)
    widened by FAMILY_MARGIN of its span each side, so that a payload beyond the range
    is placed there and reported."""
    if masses is None:
        if payload_range is None:
            raise ConfigError("payload family: give the masses or the payload range")
        lo, hi = payload_range
        pad = FAMILY_MARGIN * (hi - lo)
        masses = np.linspace(max(lo - pad, 0.0), hi + pad, FAMILY_SIZE)
    masses = np.asarray(masses, float)
    idx, sigma = _channels(sensors)
    n_samples = round(duration / sample_time) + 1
    t = sample_time * np.arange(n_samples)
    sub = 4
    n, nd = model.n_modes, model.n_modes + 2
    z = np.empty((masses.size, n_samples, 2))
    for j, m in enumerate(masses):
        mm = model.with_params(tip_mass=float(m))
        run = ff.HubDrivenBeam(mm).run(path, 0.0, t[-1], np.zeros(2 * n),
                                       steps=(n_samples - 1) * sub)
        k = np.arange(n_samples) * sub
        x = np.zeros((n_samples, 2 * nd))
        x[:, 1], x[:, nd + 1] = run.hub[0, k], run.hub[1, k]
        x[:, 0] = mm.params.gear_ratio * x[:, 1]
        x[:, 2:nd], x[:, nd + 2:] = run.z[k, :n], run.z[k, n:]
        strain_at = sensors.channels[idx[0]].position
        z[j, :, 0] = outputs.surface_strain(mm, x, strain_at)
        z[j, :, 1] = _tip_accelerations(mm, x, run.hub[2, k], run.ddq[k])
    # a channel without noise or quantisation still has the model's own error: a floor
    # of 1e-6 of its range keeps the weights finite
    floor = 1e-6 * np.abs(z).max(axis=(0, 1))
    rng = None if payload_range is None else (float(payload_range[0]),
                                              float(payload_range[1]))
    return PayloadFamily(masses, t, z, idx, np.maximum(sigma, floor), rng)


class PayloadIdentifier:
    """Recursive least squares on the payload against a :class:`PayloadFamily` (module
    docstring).

    Parameters
    ----------
    family : PayloadFamily
    m0 : float
        The starting estimate (kg): the controller's model's payload.
    std0 : float, optional
        Its standard deviation (kg); default a quarter of the family's span.
    memory : float
        The forgetting's time constant, s (:data:`MEMORY`).
    """

    def __init__(self, family: PayloadFamily, m0: float, std0: float | None = None,
                 memory: float = MEMORY):
        self.family = family
        lo, hi = float(family.masses[0]), float(family.masses[-1])
        if not lo <= m0 <= hi:
            raise ConfigError(f"payload identification: the starting payload {m0:g} kg is "
                              f"outside the family's range [{lo:g}, {hi:g}] kg")
        self.m0 = float(m0)
        self.std0 = 0.25 * (hi - lo) if std0 is None else float(std0)
        dt = float(family.t[1] - family.t[0])
        self.lam = math.exp(-dt / memory) if memory > 0 else 1.0
        self.reset()

    def reset(self) -> None:
        self._m = self.m0              # the fit's own value, extrapolated past the ends
        self.P = self.std0**2
        self._r2 = 0.0                 # the residuals' power and count, forgotten alike
        self._n = 0.0

    @property
    def estimate(self) -> float:
        """The payload estimate, kg, inside the family's range."""
        m = self.family.masses
        return float(min(max(self._m, m[0]), m[-1]))

    @property
    def out_of_range(self) -> bool:
        """Whether the estimate lies outside the design's payload range (by more than 1 %
        of its span and three standard deviations): reported, and the family's edge
        holds it, not an extrapolation."""
        f = self.family
        lo, hi = f.design_range or (float(f.masses[0]), float(f.masses[-1]))
        return payload_outside(self._m, lo, hi, self.std)

    @property
    def std(self) -> float:
        """The estimate's standard deviation, kg: the fit's covariance scaled by the
        residuals' own mean square where that exceeds the sensors' errors.  A statistical
        error: the systematic one (the members' interpolation, the loop's tracking) is
        larger, 3.1e-4 kg against a reported 2.8e-5 at 0.16 kg and 2 s (docs/rig.md)."""
        return float(payload_std(self.P, self._r2, self._n))

    def update(self, k: int, strain: float, accel: float) -> float:
        """Take sample k's two readings; returns the new estimate (kg).  Past the family's
        table the estimate holds."""
        f = self.family
        if k >= f.t.size:
            return self.estimate
        m = f.masses
        # the bracket around the fit's value, by the spacing as the compiled block finds
        # it; past an end, the end's (extrapolated)
        dm = f.spacing
        j = min(max(int(math.floor((self._m - m[0]) / dm)), 0), m.size - 2)
        m_j = m[0] + j * dm
        for c, zc in ((0, strain), (1, accel)):
            if not math.isfinite(zc):
                continue           # a lost sample teaches nothing
            S = (f.z[j + 1, k, c] - f.z[j, k, c]) / dm
            pred = f.z[j, k, c] + (self._m - m_j) * S
            h = S / f.sigma[c]
            r = (zc - pred) / f.sigma[c]
            K = self.P * h / (self.lam + h * h * self.P)
            self._m += K * r
            self.P = (self.P - K * h * self.P) / self.lam
            self._r2 = self.lam * self._r2 + (r - h * K * r) ** 2
            self._n = self.lam * self._n + 1.0
        return self.estimate


def identify_payload(family: PayloadFamily, z, m0: float, **kw):
    """Run a :class:`PayloadIdentifier` over a run's recorded measurements ``z`` (rows:
    samples, columns: the sensor set's channels, e.g. ``SimulationResult.z``); returns
    (estimate, std) per sample (kg) and the identifier."""
    ident = PayloadIdentifier(family, m0, **kw)
    z = np.asarray(z, float)
    est = np.empty(z.shape[0])
    std = np.empty(z.shape[0])
    i0, i1 = family.channels
    for k in range(z.shape[0]):
        est[k] = ident.update(k, z[k, i0], z[k, i1])
        std[k] = ident.std
    return est, std, ident
