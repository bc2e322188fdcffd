r"""The stop on friction, planned: the stuck motor stepped onto its target by torque
pulses that also leave the beam at rest (``[controller.rig] friction_max``; the rig
LQG and the composite).

At a move's end a motor on friction sticks short of its target, inside the loop's
friction dead band, and a stuck motor cannot damp the beam (docs/rig.md, "The move on
friction").  From the plan's rest on, the block (:func:`flexarm.control.kernel.stop_step`)
therefore

1. **observes the chain beyond the motor.**  Given the motor angle, the link (the hub on
   the gear spring, and the beam) is a linear chain whose input is :math:`\theta_M`
   itself,

   .. math::

       M_l \ddot y + K_l y = -k_0\,\theta_M, \qquad y = (\theta_J, q_1, \dots, q_n),

   with the motor-locked modes :math:`K_l \Phi = M_l \Phi\,\Omega^2`.  A Kalman filter of
   it reads the motor encoder as its input, ramped between two readings (held, the
   moving motor's staircase kicks the hub's own mode on the gear), and the joint
   encoder, the root strain and the tip accelerometer as its outputs.  It needs no
   friction model: the friction acts on the motor, whose angle it reads.  A last state
   is the hub's offset from the motor's rest, which only the joint encoder reads (what
   the gear's kinematics leave, such as its transmission error): the stop lands the
   hub, not :math:`\theta_M/N`.
2. **plans rounds of motor steps.**  A quick step of :math:`\theta_M/N` by
   :math:`\delta` moves the chain's rest by :math:`\delta e_J`, so mode i's phasor
   :math:`(a_i, b_i)` (displacement, velocity over frequency) moves by
   :math:`-\delta\,p_i (\cos\omega_i\tau, \sin\omega_i\tau)`, :math:`p_i = \Phi_i^T M_l
   e_J`.  A round of S steps at :math:`\tau_j = j\,\Delta` after its start is the
   least-norm solution of

   .. math::

       \sum_j \delta_j = \theta^* - \theta_M/N, \qquad
       \sum_j \delta_j p_i (\cos\omega_i\tau_j, \sin\omega_i\tau_j) = (a_i, b_i),

   for the modes slow against the sample (:data:`CANCEL_BELOW` of the sample rate):
   the hub lands on the target and those modes are left at rest.  After each step the
   round is re-solved for its remaining steps from its first estimate and the steps the
   motor encoder measured; the first row of each remaining problem's pseudo-inverse is
   precomputed here.
3. **makes each step with one sample's torque pulse** on the holding torque.  On a
   Coulomb level F a pulse P for one sample h moves the motor by
   :math:`d = (P - F) P h^2 / (2 J_M F)`, so

   .. math::

       P = F/2 + \sqrt{F^2/4 + 2 J_M F |d| / h^2}.

   F starts at the friction estimate and each measured step updates it (one level per
   direction: the bristles' preload differs), by the geometric mean with the level the
   step shows, :math:`P^2 h^2 / (2 J_M |d| + |P| h^2)`.
4. **holds**, from the first pulse on, with the friction fit's model of the told
   disturbance class :math:`a\sin\omega_E t + b\cos\omega_E t` and the table's torque:
   a stuck motor's feedback only winds up.  The block's observer is told every torque,
   pulses included; the feedback takes over again when the plan moves.

Rules (:func:`stop_design`):

* the round: :data:`STEPS` steps (at least two more than the equations), their spacing
  in whole samples between :data:`MIN_SPACING` (a step's slide and the encoder's
  :data:`flexarm.control.friction.STILL_SAMPLES`) and the round spanning half the first
  locked mode's period (a posicast spread out), the one whose least-norm steps amplify
  the errors of the round's data least (:func:`_spacing`: 23 ms for Table I);
* the rounds: as many as fit in the settle time, each after a wait of at least two
  spacings for the observer, the time left over going to those waits (two rounds after
  89 ms each for Table I); no round ends after the settle time, so that nothing moves
  the motor in the residual window, and the observer stops there;
* it engages only where the fit has found friction (the stuck-motor rule's level,
  ``TORQUE_NOISE friction_max``), at a rest that follows a move.

Measured before it was built: ``examples/friction_stop_study.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ConfigError
from .friction import STILL_SAMPLES

__all__ = ["StopDesign", "stop_design", "STEPS", "CANCEL_BELOW", "MIN_SPACING"]

#: steps per round, at the least (a round has at least two more than its equations)
STEPS = 7
#: the modes a round cancels: locked frequencies below this fraction of the sample rate
#: (2 pi / h): slow against a step's 2-5 ms slide, which then acts as a step
CANCEL_BELOW = 0.125
#: the least spacing of steps, samples: a slide and the encoder's still samples
MIN_SPACING = STILL_SAMPLES + 5
#: the chain's channels, in the order the block reads them
CHAIN_CHANNELS = ("joint_encoder", "strain_gauge", "accelerometer")


@dataclass(frozen=True)
class StopDesign:
    """The planned stop's design (module docstring): the locked chain's modes and its
    filter, the round, and the channels the block reads."""

    frequencies: np.ndarray      # locked modes, rad/s
    to_modal: np.ndarray         # Phi^T M_l: chain coordinates to modal displacements
    shift: np.ndarray            # p_i = Phi_i^T M_l e_J
    Ad: np.ndarray               # the chain's transition over one sample
    B0: np.ndarray               # ... its input from theta_M at the sample's start
    B1: np.ndarray               # ... and at its end (first-order hold)
    C: np.ndarray                # the channels' rows on (y, dy)
    D: np.ndarray                # ... and on theta_M
    R: np.ndarray                # the channels' error variances
    Q: np.ndarray                # process noise over one sample
    P0: np.ndarray               # the filter's start, diagonal
    gains: np.ndarray            # (steps, 1 + 2 cancelled): first rows of the pinvs
    channels: tuple              # the chain channels' indices in the measurement
    motor_channel: int
    cancelled: int
    steps: int
    spacing: int                 # samples
    wait: int                    # samples before each round
    settle_time: float
    motor_inertia: float
    gear_ratio: float
    sample_time: float

    @property
    def info(self) -> dict:
        return {"locked_frequencies_rad_per_s": [float(w) for w in self.frequencies],
                "cancelled_modes": self.cancelled, "steps": self.steps,
                "spacing_s": self.spacing * self.sample_time,
                "wait_s": self.wait * self.sample_time,
                "rounds_within_s": self.settle_time}


def _chain(model):
    """(M_l, K_l, k_0) of the link with theta_M as its input."""
    M = model.mass_matrix(model.rest_state())[1:, 1:]
    K = model.stiffness_matrix()
    return M, K[1:, 1:], K[1:, 0]


def _round_matrix(W, shift, tau):
    """The round's equations in its steps at times tau after its start: the hub's rest,
    then each cancelled mode's two phasor parts."""
    rows = [np.ones(tau.size)]
    for w, p in zip(W, shift, strict=True):
        rows += [p * np.cos(w * tau), p * np.sin(w * tau)]
    return np.array(rows)


def _spacing(W, shift, steps, h):
    """The spacing rule (samples): of the spacings from MIN_SPACING to the one whose
    round spans half the first mode's period, the one whose least-norm steps amplify the
    errors of the round's data least (the Frobenius norm of the pseudo-inverse).  A step
    is made to within some per cent of its size, and the data are the observer's
    estimates: spacings near a multiple of half a cancelled mode's period make that
    mode's two columns nearly dependent, and the steps large."""
    top = max(MIN_SPACING, int(np.floor(np.pi / W[0] / (steps - 1) / h)))
    cand = np.arange(MIN_SPACING, top + 1)
    norms = [np.linalg.norm(np.linalg.pinv(_round_matrix(W, shift, np.arange(steps) * s * h)))
             for s in cand]
    return int(cand[int(np.argmin(norms))])


def stop_design(model, sensors, sample_time: float, settle_time: float,
                spacing: int | None = None) -> StopDesign | None:
    """The planned stop for a controller's model read through ``sensors`` (a rig
    SensorSet), or None where it cannot be made: no motor encoder or no chain channel, or
    a round that does not fit in the settle time.  ``spacing``: the steps' spacing in
    samples (default: the rule of the module docstring)."""
    kinds = [c.kind for c in getattr(sensors, "channels", ())]
    if "motor_encoder" not in kinds:
        return None
    chans = tuple(kinds.index(k) for k in CHAIN_CHANNELS if k in kinds)
    if not chans:
        return None
    h = float(sample_time)
    M, K, k0 = _chain(model)
    w2, Phi = scipy.linalg.eigh(K, M)
    if not np.all(w2 > 0):
        raise ConfigError("the arm's motor-locked chain has a mode that does not "
                          "oscillate: the planned stop needs every mode to")
    W = np.sqrt(w2)
    m = W.size
    to_modal = Phi.T @ M
    shift = to_modal[:, 0].copy()
    nc = int(np.sum(W < CANCEL_BELOW * 2 * np.pi / h))
    steps = max(STEPS, 1 + 2 * nc + 2)
    if spacing is None:
        spacing = _spacing(W[:nc], shift[:nc], steps, h)
    spacing = max(MIN_SPACING, int(spacing))
    # the rounds that fit in the settle time, each after the observer's wait of at least
    # two spacings; the time left over goes to the waits
    n_rounds = int(np.floor(settle_time / ((steps + 2) * spacing * h) + 1e-9))
    if nc == 0 or n_rounds < 1:
        return None
    wait = int(np.floor((settle_time / n_rounds - steps * spacing * h) / h + 1e-9))
    # the chain in state-space form, theta_M ramped over each sample (first-order hold)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-Minv @ K, np.zeros((m, m))]])
    B = np.concatenate([np.zeros(m), -Minv @ k0])
    aug = np.zeros((2 * m + 2, 2 * m + 2))
    aug[:2 * m, :2 * m] = A
    aug[:2 * m, 2 * m] = B
    aug[2 * m, 2 * m + 1] = 1.0 / h
    E = scipy.linalg.expm(aug * h)
    Ad = np.eye(2 * m + 1)
    Ad[:2 * m, :2 * m] = E[:2 * m, :2 * m]
    g1, g2 = E[:2 * m, 2 * m], E[:2 * m, 2 * m + 1]
    # the channels, linearised at rest: columns (theta_M, y, dtheta_M, dy); the joint
    # encoder also reads the hub's offset from the motor's rest that the gear's
    # kinematics leave (its transmission error, its soft zone), a last state
    Cz, _ = sensors.linearize(model)
    nd = m + 1
    C = np.concatenate([Cz[list(chans)][:, 1:nd], Cz[list(chans)][:, nd + 1:],
                        np.array([[float(kinds[i] == "joint_encoder")] for i in chans])],
                       axis=1)
    D = Cz[list(chans)][:, 0]
    R = np.array([sensors.channels[i].variance for i in chans])
    if not np.all(R > 0):
        raise ConfigError("the planned stop's channels need a quantisation or a noise "
                          "(sensors.*.noise_std or counts_per_rev)")
    q_m = sensors.channels[kinds.index("motor_encoder")].variance
    # the motor encoder's error is the chain's input error; the offset may drift by a
    # tenth of a joint-encoder count per sample (it moves with the motor's steps)
    r_j = (sensors.channels[kinds.index("joint_encoder")].resolution
           if "joint_encoder" in kinds else 0.0)
    Q = np.zeros((2 * m + 1, 2 * m + 1))
    Q[:2 * m, :2 * m] = np.outer(g1, g1) * q_m + 1e-16 * np.eye(2 * m)
    Q[2 * m, 2 * m] = (0.1 * r_j)**2
    # the start: the hub within a joint-encoder count of the motor's rest (a motor count
    # without a joint encoder), the beam within about a millimetre, the rates loosely
    res = r_j or (sensors.channels[kinds.index("motor_encoder")].resolution
                  / model.params.gear_ratio)
    # the offset's prior: 100 joint-encoder counts (0.034 deg, some 2 arcmin, the size of
    # a harmonic drive's kinematic error; none without a joint encoder)
    P0 = np.array([res**2] + [1e-6] * (m - 1) + [1e-2] * m + [(100 * r_j)**2])
    # the round's problems: the remaining steps j..S-1 at tau_j = j spacing
    tau = np.arange(steps) * spacing * h
    gains = np.array([np.linalg.pinv(_round_matrix(W[:nc], shift[:nc], tau[j:]))[0]
                      for j in range(steps)])
    B0, B1 = np.append(g1 - g2, 0.0), np.append(g2, 0.0)
    return StopDesign(W, to_modal, shift, Ad, B0, B1, C, D, R, Q, P0, gains,
                      chans, kinds.index("motor_encoder"), nc, steps, spacing, wait,
                      float(settle_time), float(model.params.motor_inertia),
                      float(model.params.gear_ratio), h)
