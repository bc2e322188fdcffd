r"""Design rules for composite control of the full flexible plant.

The paper's gains (lambda = 70, a continuous-time fast LQR) do not work on the full plant
at 1 ms (``docs/flexible-design-notes.md``).  :func:`design_flexible` derives every
setting of a working fuzzy-SMC + fast-LQR composite from the arm and the sample time by
stated rules; nothing is fitted to a simulated result:

* **time-scale separation**: the slow loop's sliding-surface slope and fuzzy s-loop gain
  are :math:`\lambda = g = \omega_1 / \sigma`, with :math:`\omega_1` the first chain
  frequency with the motor locked (the frequency the slow loop "sees") and the separation
  factor :math:`\sigma` = 2 by default;
* **the slow law sees the slow band only**: the fuzzy law's :math:`\dot s` (a difference of
  the measured hub rate, which carries the flexible and gear modes) is low-passed at
  :math:`\omega_1`;
* **the fast gain is designed for the sampled loop**: a discrete LQR on the ZOH fast
  subsystem (``FastFeedback.dlqr``) with the paper's Q; R is the first decade up from
  the paper's 100 for which the linearised sampled composite loop (plant, fuzzy law with
  its memory and filter, fast gain: :func:`flexarm.control.analysis.sampled_closed_loop`) is
  stable;
* **the actuator**: torque limit 1.91 N m, the peak torque of the rig's motor;
* the fuzzy output gain still covers :math:`|E| + \xi` (``FuzzySMC.design_gains``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..arm import ArmModel
from ..errors import ConfigError
from .analysis import sampled_closed_loop
from .composite import Composite
from .fast import FastFeedback
from .laws import FuzzySMC

__all__ = ["FlexibleDesign", "design_flexible", "PAPER_Q", "RIG_TORQUE_LIMIT"]

PAPER_Q = (100.0, 10.0, 10.0, 10.0)
RIG_TORQUE_LIMIT = 1.91
R_CANDIDATES = (1e2, 1e3, 1e4, 1e5, 1e6)


@dataclass(frozen=True)
class FlexibleDesign:
    """The settings :func:`design_flexible` chose, and how to build the controllers."""

    lam: float
    s_gain: float
    ds_filter: float
    R: float | None
    omega_1: float
    separation: float
    sample_time: float
    rho: float
    disturbance_bound: float
    xi: float
    Q: tuple
    torque_limit: float | None
    radii: dict = field(default_factory=dict)
    boundary_layer: float = 0.0

    @property
    def stable(self) -> bool:
        return self.R is not None

    def slow(self, model: ArmModel, reference=None) -> FuzzySMC:
        """The fuzzy SMC of this design on ``model`` (the controller's model)."""
        return FuzzySMC.design(model, reference, lam=self.lam, rho=self.rho,
                               disturbance_bound=self.disturbance_bound, xi=self.xi,
                               sample_time=self.sample_time, s_gain=self.s_gain,
                               ds_filter=self.ds_filter, boundary_layer=self.boundary_layer)

    def fast(self, model: ArmModel) -> FastFeedback:
        if self.R is None:
            raise ConfigError("no candidate R gives a stable sampled composite loop; "
                              f"spectral radii {self.radii}")
        return FastFeedback.dlqr(model, self.sample_time, self.Q, self.R)

    def composite(self, model: ArmModel, reference=None, with_fast: bool = True) -> Composite:
        """Slow law + fast LQR (or the slow law alone, ``with_fast=False``), torque-limited."""
        fast = self.fast(model) if with_fast else None
        return Composite(self.slow(model, reference), fast, torque_limit=self.torque_limit)

    def settings(self) -> dict:
        return {"lambda": self.lam, "s_gain": self.s_gain, "ds_filter": self.ds_filter,
                "R": self.R, "omega_1_locked": self.omega_1, "separation": self.separation,
                "sample_time": self.sample_time, "rho": self.rho,
                "disturbance_bound": self.disturbance_bound, "xi": self.xi,
                "Q": list(self.Q), "torque_limit": self.torque_limit,
                "boundary_layer": self.boundary_layer,
                "spectral_radius_by_R": {f"{k:g}": v for k, v in self.radii.items()}}


def design_flexible(model: ArmModel, sample_time: float = 1e-3, separation: float = 2.0,
                    rho: float = 2.0, disturbance_bound: float = 20.0, xi: float = 2.0,
                    Q=PAPER_Q, R_candidates=R_CANDIDATES,
                    torque_limit: float | None = RIG_TORQUE_LIMIT,
                    boundary_layer: float = 0.0) -> FlexibleDesign:
    r"""Composite fuzzy-SMC + discrete fast-LQR design for the full plant, by the module's rules.

    Parameters
    ----------
    model : ArmModel
        The controller's model (nominal arm).
    sample_time : float
        Controller sample time Ts, s.
    separation : float
        :math:`\sigma` in :math:`\lambda = g = \omega_1/\sigma`; > 1.
    rho, disturbance_bound, xi : float
        Switching gain and the disturbance bound the fuzzy output gain must cover.
    Q : sequence
        Fast-state weights (4 per-kind values or 2n+2), as ``FastFeedback.dlqr``.
    R_candidates : sequence of float
        Tried in increasing order; the first that gives a stable loop is chosen.
    torque_limit : float or None
        Actuator limit, N m.
    boundary_layer : float
        Of the switching term (0: the paper's pure sgn).

    Returns
    -------
    FlexibleDesign
        ``R`` is None when no candidate is stable (``radii`` says how far each was).
    """
    if not separation > 1.0:
        raise ConfigError(f"design.separation = {separation} is out of range: must be > 1")
    omega_1 = float(model.chain_frequencies(motor_locked=True)[0])
    lam = omega_1 / separation
    base = dict(lam=lam, s_gain=lam, ds_filter=omega_1, omega_1=omega_1,
                separation=float(separation), sample_time=float(sample_time), rho=float(rho),
                disturbance_bound=float(disturbance_bound), xi=float(xi),
                Q=tuple(float(v) for v in np.ravel(Q)), torque_limit=torque_limit,
                boundary_layer=float(boundary_layer))
    probe = FlexibleDesign(R=None, **base)
    slow = probe.slow(model)
    radii = {}
    chosen = None
    for R in sorted(float(r) for r in R_candidates):
        fast = FastFeedback.dlqr(model, sample_time, probe.Q, R)
        _, z = sampled_closed_loop(model, Composite(slow, fast))
        radii[R] = float(np.abs(z).max())
        if radii[R] < 1.0:
            chosen = R
            break
    return FlexibleDesign(R=chosen, radii=radii, **base)
