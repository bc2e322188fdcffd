r"""The integrators between samples: RK4, its step set by the plant's fastest mode, and
ETD4, which integrates the stiff linear part (the gear spring) exactly.

**RK4** (:class:`RK4`): ``n_sub = ceil(Ts * omega_max / omega_h)`` substeps per sample,
with ``omega_max`` the fastest free-chain frequency (the gear mode, 5,234 rad/s at n = 2)
and ``omega_h = 0.5`` by default (11 substeps per ms at n = 2).  At that step RK4 damps
the top (gear) mode by about ``(omega h)^6 / 144 = 1e-4`` per step.  Against DOP853 at
rtol 1e-10 (``tests/test_integrator.py``) the default step is accurate to about 1e-6 of
peak on the joint angle and tip deflection in a smooth open loop (measured 4e-8 and
4e-7 at n = 2) and in the re-tuned closed loop.  It is less accurate where the torque
excites the undamped gear mode and the run is long, or where n is large: 3.7e-5 of peak
tip deflection on the 2 s "bang-bang small" case of ``docs/fidelity.md`` (its torque
steps ring the gear mode; the phase error of RK4 at omega h = 0.5 adds up over 22,000
steps) and 1.4e-5 at n = 6 on the paper-amplitude case; about 4e-4 with a stiff
continuous-time fast feedback at Ts = 0.2 ms.  Halving omega_h cuts the error by 16.

**ETD4** (:class:`ETD4`): the exponential fourth-order Runge-Kutta method of Cox and
Matthews (ETDRK4, J. Comput. Phys. 176 (2002) 430-455).  Write the plant as
:math:`\dot x = Ax + N(x, t)` with

.. math::

    A = \begin{pmatrix} 0 & I \\ -M(q_0)^{-1}K & 0 \end{pmatrix},

the gear spring and the beam's stiffness K on the mass matrix frozen at the state q_0 at
the start of each sample (at rest, the undamped linearisation of every option there), and
N the rest: the change of the inertia along the sample, the velocity forces, the
damping, the held torque and the disturbance.  With :math:`\varphi_k` the phi-functions
of :math:`Ah`, one step is

.. math::

    a = e^{Ah/2}x + \tfrac h2\varphi_1(\tfrac{Ah}2)N(x, t), \quad
    b = e^{Ah/2}x + \tfrac h2\varphi_1(\tfrac{Ah}2)N(a, t + \tfrac h2), \quad
    c = e^{Ah/2}a + \tfrac h2\varphi_1(\tfrac{Ah}2)(2N(b, t + \tfrac h2) - N(x, t)),

    x^+ = e^{Ah}x + h[(\varphi_1 - 3\varphi_2 + 4\varphi_3)N_x
          + 2(\varphi_2 - 2\varphi_3)(N_a + N_b) + (4\varphi_3 - \varphi_2)N_c],

four evaluations of the RHS, classical order 4, and the linear part integrated exactly:
the step no longer depends on the gear mode.  Only the remainder is approximated.  For
``"elastica"`` it is mild: its bending energy is exactly quadratic, so every elastic
force is in A, and N is the change of the inertia along one sample, the velocity forces
and the damping.  The matrices (``flexarm.arm.kernel.etd_freeze``) are power series of
the (n+2)-square M(q_0)^-1 K, 1.3 us per sample at n = 2; the closed loop then runs at
0.55x the speed of the stiffened RK4 loop.  For ``"linear"`` without damping N is the
torque alone and ETD4 is the exact zero-order-hold flow.

Why A is frozen per sample, and not once at rest (the prototype's form, issue 13's
first design): at rest, the inertia's change with the shape was left in N, multiplying
the stiff gear force there.  Where the undamped gear mode rings at large deflection the
energy then grew without bound: a beam released at rest from 20 cm of tip deflection
(29 % of L) gained 83 % of its energy in 10 s at 3 substeps, and one also turning at
2 rad/s diverged within 6 s.  Frozen per sample, the first holds its energy to 1e-4 over
10 s (9.5e-5).  What remains, in that extreme case only (gear mode excited to about 2 mrad, i.e.
+-10 rad/s of hub rate at 833 Hz, undamped, the beam at 20-30 cm and the hub turning):
the energy grows by 4 % (20 cm) and 20 % (30 cm) over 20 s at 3 substeps, and by 5e-4 and
1.3e-3 at 6 substeps (``ETD4(min_substeps=6)``), where RK4 loses 1 % (the gear mode's
share) and then holds.  The velocity forces of that fast hub rate are the likely source;
freezing per substep did not remove it.  Use RK4, or 6 substeps, for long free-vibration
runs of the undamped arm started far from equilibrium with the gear not preloaded.

Its substep rule, the prototype's: h <= Ts / 3 and omega_b h <= ``omega_h`` (0.5),
omega_b the fastest clamped-beam frequency (``modes.omega.max()``), i.e.
``max(3, ceil(Ts omega_b / 0.5))`` substeps: 3 for n = 2..4, 5 at n = 5, 7 at n = 6 (RK4:
11 to 27).  The prototype set the first bound on the rest-frozen form (h = Ts/2 left
2.3e-5 of peak at n = 3) and the second for the part of N that oscillates at the top
beam mode (without it, n = 6 at 3 substeps had 2e-5).  With A frozen per sample, against
DOP853 (rtol 1e-10, ``tests/test_integrator.py``) at the rule: at most 2.3e-8 of peak on
the two paper-amplitude open loops for n = 2..6, 1.5e-9 on the 2 s "bang-bang small"
(RK4 3.7e-5), 8e-9 in the re-tuned composite closed loop.

ETD4 is the default for ``"elastica"`` and ``"linear"`` (:func:`default_integrator`);
RK4 stays the default of the other options, whose results are then those of before
issue 13.  ETD4 integrates them too: ``"stiffened"`` to 1.3e-8 (n = 2) and 1.4e-6
(n = 4) on the larger paper-amplitude case, ``"paper"`` to 1.6e-8 at the paper's
amplitude (the rest-frozen form diverged there: its gear mode slides from 5,234 to about
500 rad/s as I_0 + q^T M_u q grows, which the frozen A now follows).  It is refused for
the rigid plant only, which has no stiff linear part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..arm.kernel import EX_A, EX_E, EX_E2, EX_F1, EX_F2, EX_F3, EX_P, METHOD_ETD4, METHOD_RK4
from ..errors import ConfigError

__all__ = ["RK4", "ETD4", "INTEGRATORS", "etd_matrices",
           "default_integrator", "default_integrator_name", "make_integrator"]

#: the ``[simulation] integrator`` options
INTEGRATORS = ("etd4", "rk4")

#: the options whose default integrator is ETD4 (the others keep RK4, and their results)
ETD4_DEFAULT_FOR = ("elastica", "linear")

# ETD4 integrates every link option.  With A frozen at rest (the prototype's form) "paper"
# and "stiffened_second_order" diverged, their gear mode sliding from 5,234 to about 500
# rad/s as I_0 + q^T C q grows; frozen at each sample, A follows it (1.5e-8 of peak
# against DOP853 for "paper" at the paper's amplitude, n = 2).


@dataclass(frozen=True)
class RK4:
    """Fixed-step classical RK4 between samples, step set by the fastest mode.

    ``omega_h``: the largest omega_max * h allowed.  ``min_substeps`` applies to
    plants without fast modes (the rigid model).
    """

    omega_h: float = 0.5
    min_substeps: int = 4

    name = "RK4"
    method = METHOD_RK4

    def __post_init__(self):
        if not 0.0 < self.omega_h <= 2.0:
            raise ConfigError(f"simulation.omega_h = {self.omega_h} is out of range: "
                              "must be > 0 and <= 2 (RK4 is unstable beyond 2.8)")
        if not 1 <= self.min_substeps <= 100000:
            raise ConfigError(f"simulation.min_substeps = {self.min_substeps} is out of range: "
                              "allowed 1 to 100000")

    def check(self, plant) -> None:
        """RK4 integrates every plant."""

    def substeps(self, plant, sample_time: float) -> int:
        """Substeps per sample: the step keeps omega_max h <= omega_h."""
        return max(self.min_substeps,
                   math.ceil(sample_time * plant.max_frequency / self.omega_h - 1e-9))

    def matrices(self, plant, hstep: float) -> np.ndarray:
        """None needed: an empty (7, 0, 0) array in the compiled loop's ``etd`` slot."""
        return np.zeros((7, 0, 0))


#: ETD4's step on a drive with hysteresis: omega_hyst h <= this
#: (:meth:`flexarm.arm.drive.Drive.hysteresis_frequency`).  The hysteresis state is
#: relaxed at the twist rate of the substep's start, so a reversal inside a substep moves
#: it the wrong way for the rest of that substep, and the error feeds the gear mode.
#: Measured on rig_sine with 1 arcmin of loss (omega_hyst = 376 rad/s), hub error over
#: [1, 2] s by substeps per ms: 3 -> 0.0077 deg (a numerical limit cycle at 84 Hz),
#: 5 -> 0.0016, 6 -> 0.00097, 8 -> 0.00048, 10 -> 0.00054, 48 -> 0.00059; RK4 at 53 ->
#: 0.00055.  0.04 gives 10 substeps there, 11 for the size-17 drive.
HYSTERESIS_OMEGA_H = 0.04


@dataclass(frozen=True)
class ETD4:
    """ETDRK4 with the linear part frozen at each sample (module docstring).

    ``omega_h``: the largest omega_b * h allowed, omega_b the fastest clamped-beam
    frequency (the gear mode, integrated exactly, sets nothing); ``min_substeps``: at
    least this many steps per sample (3: h <= Ts / 3).
    """

    omega_h: float = 0.5
    min_substeps: int = 3

    name = "ETD4"
    method = METHOD_ETD4

    def __post_init__(self):
        if not 0.0 < self.omega_h <= 2.0:
            raise ConfigError(f"simulation.omega_h = {self.omega_h} is out of range: "
                              "must be > 0 and <= 2 (ETD4 bounds the fastest beam mode's "
                              "omega h; beyond 2 its explicit remainder is inaccurate)")
        if not 1 <= self.min_substeps <= 100000:
            raise ConfigError(f"simulation.min_substeps = {self.min_substeps} is out of range: "
                              "allowed 1 to 100000")

    def check(self, plant) -> None:
        """ConfigError where ETD4 cannot integrate the plant: the rigid plant (and any
        option ETD4 cannot integrate: none at present)."""
        check_etd4(plant.model.nonlinearity, plant.rigid)

    def substeps(self, plant, sample_time: float) -> int:
        """Substeps per sample: h <= Ts / min_substeps and omega_b h <= omega_h."""
        omega_b = float(np.max(plant.model.modes.omega))
        # the drive's micro-damping stays explicit: its rate times h at most 1, where
        # RK4's stage on a decay is within 2 % of exp(-rate h) (flexarm.arm.friction)
        rate = getattr(plant, "explicit_rate", 0.0)
        omega_hyst = getattr(plant, "hysteresis_frequency", 0.0)
        return max(self.min_substeps,
                   math.ceil(sample_time * omega_b / self.omega_h - 1e-9),
                   math.ceil(sample_time * rate - 1e-9),
                   math.ceil(sample_time * omega_hyst / HYSTERESIS_OMEGA_H - 1e-9))

    def matrices(self, plant, hstep: float) -> np.ndarray:
        """Scratch for the (7, ns, ns) matrices of :func:`etd_matrices`, which the kernel
        fills from the frozen mass matrix at each sample (``arm.kernel.etd_freeze``)."""
        ns = plant.state_size
        return np.zeros((7, ns, ns))


def check_etd4(nonlinearity: str, rigid: bool = False) -> None:
    """The one-line ConfigError where ETD4 cannot integrate a plant."""
    if rigid:
        raise ConfigError('simulation.integrator = "etd4" is for the flexible plant: the '
                          'rigid plant has no stiff linear part to integrate exactly; use '
                          '"rk4"')


def frozen_matrix(model, x=None) -> np.ndarray:
    """ETD4's linear part at the state x (default rest): [[0, I], [-M(q)^-1 K, 0]], M(q)
    the model's mass matrix, K its stiffness matrix; the top rows exactly [0 I], so that
    the remainder N = f - A x has a zero top half.  The readable reference of what the
    kernel freezes at each sample (``flexarm.arm.kernel.etd_freeze``)."""
    x = model.rest_state() if x is None else np.asarray(x, float)
    nd = model.n_modes + 2
    A = np.zeros((2 * nd, 2 * nd))
    A[:nd, nd:] = np.eye(nd)
    A[nd:, :nd] = -np.linalg.solve(model.mass_matrix(x), model.stiffness_matrix())
    return A


def etd_matrices(A: np.ndarray, hstep: float) -> np.ndarray:
    r"""(7, ns, ns): A, :math:`e^{Ah}`, :math:`e^{Ah/2}`, :math:`\tfrac h2\varphi_1(Ah/2)`,
    and the ETDRK4 weights :math:`h(\varphi_1 - 3\varphi_2 + 4\varphi_3)`,
    :math:`h(\varphi_2 - 2\varphi_3)`, :math:`h(4\varphi_3 - \varphi_2)` at Ah.

    The phi-functions come from one exponential of the augmented block matrix
    [[hA, I, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]], whose first block row is
    :math:`(e^{hA}, \varphi_1, \varphi_2, \varphi_3)` (Higham, *Functions of Matrices*,
    10.7.4): no inverse of A, which is singular (the rigid-body mode), and none of the
    cancellation of the closed forms.
    """
    ns = A.shape[0]

    def phis(h):
        Z = np.zeros((4 * ns, 4 * ns))
        Z[:ns, :ns] = h * A
        for k in range(3):
            Z[k * ns:(k + 1) * ns, (k + 1) * ns:(k + 2) * ns] = np.eye(ns)
        F = scipy.linalg.expm(Z)
        return [F[:ns, k * ns:(k + 1) * ns] for k in range(4)]

    E, p1, p2, p3 = phis(hstep)
    E2, q1, _, _ = phis(0.5 * hstep)
    out = np.empty((7, ns, ns))
    out[EX_A] = A
    out[EX_E] = E
    out[EX_E2] = E2
    out[EX_P] = 0.5 * hstep * q1
    out[EX_F1] = hstep * (p1 - 3.0 * p2 + 4.0 * p3)
    out[EX_F2] = hstep * (p2 - 2.0 * p3)
    out[EX_F3] = hstep * (4.0 * p3 - p2)
    return np.ascontiguousarray(out)


def default_integrator_name(nonlinearity: str, rigid: bool = False) -> str:
    """``"etd4"`` for the flexible ``"elastica"`` and ``"linear"`` plants, else ``"rk4"``."""
    return "etd4" if not rigid and nonlinearity in ETD4_DEFAULT_FOR else "rk4"


def make_integrator(name: str, omega_h: float = 0.5):
    """The integrator of a ``[simulation] integrator`` option."""
    if name not in INTEGRATORS:
        raise ConfigError(f"simulation.integrator = {name!r} is not allowed; choose one of "
                          f"{', '.join(INTEGRATORS)}")
    return ETD4(omega_h) if name == "etd4" else RK4(omega_h)


def default_integrator(plant):
    """The default integrator of a plant (:func:`default_integrator_name`)."""
    return make_integrator(default_integrator_name(plant.model.nonlinearity, plant.rigid))
