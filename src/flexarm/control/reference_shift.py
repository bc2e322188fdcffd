r"""Paths that move a servo's joint reference: a plug-in internal model and integral
force feedback from the root strain gauge.

Both act on a measurement-feedback block (A, B, Bw, C, D) whose input is z - z_ref (all
channels), such as :func:`flexarm.control.hub_loop.hub_loop_blocks`, by shifting the joint
encoder's reference by

.. math::

    \rho_k = G\, r_k, \qquad r_{k+1} = F r_k + B_r (z_k - z^{ref}_k),

so the servo sees :math:`e - \rho` on its joint channel.  The hub error itself,
:math:`e = \theta_J - \theta_J^{ref}`, is not changed by the shift: it is what the paths
read and what the targets measure.

**Plug-in internal model** (:func:`plug_in_resonators`).  One resonator per frequency
:math:`\omega_k`, driven by the hub error.  On the controller's model the servo closed
loop carries a reference shift to the hub error as :math:`T(j\omega)`
(:func:`shift_response`), and the resonator's impulse response is

.. math::

    \rho(t) = -\frac{2\sigma}{|T_k|}\cos(\omega_k t + \arg T_k)\,T_s, \qquad
    T_k = T(j\omega_k),

so that, averaged over a period, the error's phasor at :math:`\omega_k` obeys
:math:`\dot c = -\sigma c`: each harmonic of the error decays at :math:`\sigma` on the
model.  The averaging holds while :math:`\sigma` is small against the spacing of the
frequencies and :math:`T` varies little across :math:`\sigma`; the loop's poles are what
decides (:func:`flexarm.control.analysis.block_closed_loop`).

**Integral force feedback** (:func:`integral_force_feedback`).  The root strain gauge
reads the beam's moment on the hub.  Moving a held hub at a rate proportional to that
moment, :math:`\dot\rho = g\,\varepsilon` (here with a leak :math:`a`, so that a constant
strain does not walk the hub away), makes the hub yield to the beam: with a collocated
sensor this takes energy out of every beam mode the servo's bandwidth reaches.  It is the
only way a hub actuator damps the beam's clamped modes, and the hub's motion is the price.

The rig's servo feedback (:func:`flexarm.control.rig.design_rig`, ``feedback="servo"``)
is the hub servo with the plug-in internal model, by rule.  Integral force feedback is a
study piece: with the internal model the loop is unstable (``docs/rig.md``, "A plug-in
internal model and integral force feedback, a study").
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from . import analysis
from .lqg import resonator_block

__all__ = ["shift_reference", "shift_response", "plug_in_resonators",
           "integral_force_feedback"]


def _channel(sensors, kind: str, what: str) -> int:
    if sensors.ideal:
        raise ConfigError(f"{what} reads the rig's sensors, not the ideal full state")
    kinds = [ch.kind for ch in sensors.channels]
    if kind not in kinds:
        raise ConfigError(f"{what} needs a {kind} in [sensors]")
    return kinds.index(kind)


def shift_reference(blocks, sensors, F, B_r, G, direct: bool = True):
    """The block with its joint reference shifted by rho = G r, r+ = F r + B_r (z - z_ref).

    State (servo, r).  The servo's joint input becomes e - rho: its state update by
    -B[:, j] rho and, if ``direct``, its output by -D[0, j] rho.  ``direct = False``
    shifts only what the servo's state reads (the hub servo's integrals), not its
    proportional term: the shift then has no 1/s tail at high frequency in the torque."""
    A, B, Bw, C, D = blocks
    j = _channel(sensors, "joint_encoder", "a reference shift")
    F, B_r, G = np.atleast_2d(F), np.atleast_2d(B_r), np.atleast_1d(G)
    nc, nr = A.shape[0], F.shape[0]
    if B_r.shape != (nr, B.shape[1]) or G.shape != (nr,):
        raise ValueError(f"shift blocks of shapes F {F.shape}, B_r {B_r.shape}, G "
                         f"{G.shape} do not fit a servo of {B.shape[1]} channels")
    A2 = np.zeros((nc + nr, nc + nr))
    A2[:nc, :nc] = A
    A2[:nc, nc:] = -np.outer(B[:, j], G)
    A2[nc:, nc:] = F
    C2 = np.zeros((C.shape[0], nc + nr))
    C2[:, :nc] = C
    if direct:
        C2[:, nc:] = -np.outer(D[:, j], G)
    return (A2, np.vstack([B, B_r]), np.concatenate([Bw, np.zeros(nr)]), C2, D.copy())


def shift_response(blocks, sensors, model, sample_time: float, omegas,
                   direct: bool = True, plant=None) -> np.ndarray:
    """T(j omega): a shift of the joint reference to the joint encoder's reading, on the
    sampled loop of ``blocks`` around ``model`` linearised at rest (complex, per omega);
    ``direct`` as in :func:`shift_reference`; ``plant``: ``model``'s
    :func:`~flexarm.control.analysis.sampled_plant`, to reuse.

    1 means the hub follows the shift exactly."""
    A, B, Bw, C, D = blocks
    j = _channel(sensors, "joint_encoder", "a reference shift")
    if int(sensors.delay):
        raise ConfigError("shift_response: sensors.delay = 1 is not supported; allowed: 0")
    if plant is None:
        plant = analysis.sampled_plant(model, sample_time, sensors)
    Acl, _, n = analysis.block_closed_loop(blocks, sample_time, sensors, model, plant)
    _, Pg, Cp = plant
    nc = A.shape[0]
    # a shift +rho of the reference is -rho on the block's joint input
    dj = D[0, j] if direct else 0.0
    b = np.zeros(Acl.shape[0])
    b[:n] = -Pg[:, 0] * dj
    b[n:n + nc] = -B[:, j] - Bw * dj
    eye = np.eye(Acl.shape[0])
    out = np.empty(len(omegas), complex)
    for i, w in enumerate(omegas):
        x = np.linalg.solve(np.exp(1j * w * sample_time) * eye - Acl, b)
        out[i] = Cp[j] @ x[:n]
    return out


def plug_in_resonators(blocks, sensors, model, sample_time: float, omegas,
                       decay: float, direct: bool = True, plant=None):
    """``blocks`` with a resonator per frequency in ``omegas`` (rad/s) shifting the joint
    reference, each harmonic of the hub error decaying at ``decay`` (1/s) on ``model``
    (module docstring); ``direct`` and ``plant`` as in :func:`shift_response`.  Resonator state
    (cos, sin) per frequency, after the servo's."""
    j = _channel(sensors, "joint_encoder", "the plug-in internal model")
    omegas = [float(w) for w in omegas]
    nyquist = np.pi / sample_time
    for w in omegas:
        if not (np.isfinite(w) and 0.0 < w < nyquist):
            raise ConfigError(f"internal model frequency {w!r} rad/s; allowed: 0 < omega "
                              f"< {nyquist:.4g} rad/s (the Nyquist frequency)")
    if not (np.isfinite(decay) and decay > 0):
        raise ConfigError(f"internal model decay = {decay!r}; allowed: a rate > 0 1/s")
    T = shift_response(blocks, sensors, model, sample_time, omegas, direct, plant)
    if np.any(np.abs(T) < 1e-6):
        raise ConfigError("the servo does not move the hub at an internal model "
                          "frequency (|T| < 1e-6): leave that frequency out")
    F, b = resonator_block(omegas, sample_time, integral=False)
    G = np.zeros(F.shape[0])
    # F^k (0, Ts) = Ts (sin k wTs, cos k wTs): this G makes the impulse response
    # -(2 decay / |T|) Ts cos(w t + arg T)
    g = 2.0 * decay / np.abs(T)
    G[0::2] = g * np.sin(np.angle(T))
    G[1::2] = -g * np.cos(np.angle(T))
    B_r = np.zeros((F.shape[0], blocks[1].shape[1]))
    B_r[:, j] = b
    return shift_reference(blocks, sensors, F, B_r, G, direct)


def integral_force_feedback(blocks, sensors, sample_time: float, gain: float,
                            leak: float):
    """``blocks`` with the joint reference moving at ``gain`` (rad/s per unit strain) times
    the root strain's deviation, through a leaky integral of corner ``leak`` (rad/s)."""
    s = _channel(sensors, "strain_gauge", "integral force feedback")
    if not np.isfinite(gain):
        raise ConfigError(f"integral force feedback gain = {gain!r}; allowed: a finite "
                          "number, rad/s per unit strain")
    if not (np.isfinite(leak) and leak >= 0):
        raise ConfigError(f"integral force feedback leak = {leak!r}; allowed: >= 0 rad/s")
    F = np.array([[np.exp(-leak * sample_time)]])
    B_r = np.zeros((1, blocks[1].shape[1]))
    B_r[0, s] = sample_time
    return shift_reference(blocks, sensors, F, B_r, np.array([float(gain)]))
