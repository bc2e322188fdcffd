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
:math:`\omega_k`, driven by the hub error: :math:`r_{k+1} = F r_k + b\,e_k` with
:math:`F` the exact rotations of :func:`flexarm.control.lqg.resonator_block`.  On the
controller's model the servo closed loop carries a reference shift to the hub reading as
:math:`T(z)` (:func:`shift_response`), so the loop with the resonators has a pole at
:math:`z` exactly where

.. math::

    T(z)\, G\,(zI - F)^{-1} b = 1 .

That condition is linear in :math:`G`: asked at the m points
:math:`z_k = e^{(-\sigma + j\omega_k) T_s}` it is m complex, 2m real equations for the 2m
entries of :math:`G`, and their solution places the resonators' poles at
:math:`-\sigma \pm j\omega_k` on the model, whatever their spacing (the servo's own poles
and the beam's move, and are checked apart).  For a single resonator with :math:`\sigma`
small it is, to first order in :math:`\sigma`, the averaged rule
:math:`\rho(t) = -(2\sigma/|T_k|)\cos(\omega_k t + \arg T_k)\,T_s`, the phasor of the
error at :math:`\omega_k` obeying :math:`\dot c = -\sigma c`; with several resonators at
:math:`\sigma = 5` /s, 6 rad/s apart, the averaged rule leaves poles decaying at 0.6 /s,
and the placement is what holds the stated rate.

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


def _shift_at(blocks, sensors, model, sample_time, zs, direct, plant):
    """T(z) at each z of ``zs``: a shift of the joint reference to the joint encoder's
    reading on the sampled loop of ``blocks`` around ``model`` (``plant``: its sampled
    plant, or None); ``direct`` as in :func:`shift_reference`."""
    A, B, Bw, C, D = blocks
    j = _channel(sensors, "joint_encoder", "a reference shift")
    if plant is None:
        plant = analysis.sampled_plant(model, sample_time, sensors)
    # a shift +rho of the reference is -rho on the block's joint input; its direct
    # torque reaches the plant now, or with a computation delay at the next sample
    dj = D[0, j] if direct else 0.0
    if int(sensors.delay):
        return analysis.block_response(blocks, sample_time, sensors, plant, zs,
                                       np.zeros(plant[1].shape[0]), -B[:, j] - Bw * dj, j,
                                       b_held=-dj)
    return analysis.block_response(blocks, sample_time, sensors, plant, zs,
                                   -plant[1][:, 0] * dj, -B[:, j] - Bw * dj, j)


def shift_response(blocks, sensors, model, sample_time: float, omegas,
                   direct: bool = True, plant=None) -> np.ndarray:
    """T(j omega): a shift of the joint reference to the joint encoder's reading, on the
    sampled loop of ``blocks`` around ``model`` linearised at rest (complex, per omega);
    ``direct`` as in :func:`shift_reference`; ``plant``: ``model``'s
    :func:`~flexarm.control.analysis.sampled_plant`, to reuse.

    1 means the hub follows the shift exactly."""
    zs = np.exp(1j * np.asarray(omegas, float) * sample_time)
    return _shift_at(blocks, sensors, model, sample_time, zs, direct, plant)


def plug_in_resonators(blocks, sensors, model, sample_time: float, omegas,
                       decay: float, direct: bool = True, plant=None):
    """``blocks`` with a resonator per frequency in ``omegas`` (rad/s) shifting the joint
    reference, its poles placed at -decay +- j omega_k on ``model`` (1/s; module
    docstring); ``direct`` and ``plant`` as in :func:`shift_response`.  Resonator state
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
    zs = np.exp((-decay + 1j * np.asarray(omegas)) * sample_time)
    T = _shift_at(blocks, sensors, model, sample_time, zs, direct, plant)
    if np.any(np.abs(T) < 1e-6):
        raise ConfigError("the servo does not move the hub at an internal model "
                          "frequency (|T| < 1e-6): leave that frequency out")
    F, b = resonator_block(omegas, sample_time, integral=False)
    # the pole condition T(z) G (zI - F)^-1 b = 1 at each z_k, real and imaginary parts
    eye = np.eye(F.shape[0])
    rows, rhs = [], []
    for z, t in zip(zs, T, strict=True):
        v = np.linalg.solve(z * eye - F, b)
        rows += [v.real, v.imag]
        rhs += [(1.0 / t).real, (1.0 / t).imag]
    try:
        G = np.linalg.solve(np.array(rows), np.array(rhs))
    except np.linalg.LinAlgError:
        raise ConfigError("internal model frequencies "
                          f"{[round(w, 4) for w in omegas]} rad/s: two coincide, the "
                          "resonators' poles cannot be placed apart") from None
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
