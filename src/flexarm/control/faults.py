r"""The controller's measurement gate, its safe stop and its status.

Every sample a block controller (:class:`flexarm.control.lti.LinearController`, and so
every rig design) reads passes a validity gate per channel, inside the compiled block
(:func:`flexarm.control.kernel.gate_measurement`), so that flexarm's loop and
``step(t, z)`` from plain Python behave alike.  A sample is **rejected** when it is

* non-finite (a read error, a dropped packet);
* beyond the channel's full scale (``sensors.<channel>.full_scale``: a reading at the
  rail is not a measurement);
* **stuck**: bit-identical for :data:`STUCK_TIME` while the channel's own reference
  moved by more than the loop's tracking error and the channel's noise can hide (16
  quanta plus six standard deviations), so that an arm held at rest, whose encoder may
  legitimately read the same count for seconds, is never called stuck;
* a **jump**: off its extrapolation from the last accepted readings by more than the
  physics allows in one sample (below), for at most :data:`REACQUIRE_TIME` in a row: a
  change that lasts is believed.

A rejected sample is replaced by its **prediction**: for a design with a Kalman filter,
the filter's predicted measurement :math:`C\hat x_{k|k-1}` (its innovation is then zero:
that channel skips its update); for the servo, one encoder's deviation from the other's,
:math:`\delta\theta_J = \delta\theta_M / N` and back (the gear's twist differs from
its planned one by the feedback torque over K, 1e-7 rad on the rig's tasks), and for its
other channels, as for a user's block, the last accepted deviation from the reference,
which on a tracking loop is within its error of the truth (for a stuck channel, the
deviation it had when it first read the value it is stuck at).  Where a prediction needs
a channel rejected in the same sample, the last accepted deviation stands in.
Each rejected sample is counted.

The jump bounds of a rig design.  An **encoder** reads a coordinate whose acceleration
the torque limit bounds: its second difference, the reading against the straight line
through the last two accepted ones, is at most :math:`A T_s^2` plus eight quanta and
twelve standard deviations of its noise, with :math:`A = 2\tau_{max}/J_M` for the motor
and :math:`2N\tau_{max}/M_s` for the joint (the torque, plus the gear's reaction at
most as large; 0.18 rad and 2.6 mrad per sample squared on Table I: a spike of a few
counts passes, a packet error does not).  The **beam's channels** (strain gauge,
accelerometer) ring at the beam's and the gear's own frequencies, up to and beyond the
sample rate, whenever the arm is disturbed (the accelerometer swings 5.5 m/s^2 per
sample after a 5 mrad start error), so nothing but their size bounds how fast they
move: a swing of twice the planned peak in one sample, :math:`J_i = 2\max_k|z^{ref}_{k,i}|
+ 6\sigma_i`.  An outlier below that passes into the estimator as noise (measured: 20
spikes/s of 30 m/s^2 on the accelerometer take the LQG sine from 0.00075 to ~0.015
deg); a spike above it, a non-finite sample, a saturated (stuck-at-the-rail) or frozen
channel are rejected.

**Safe stop.** Without a valid encoder sample (motor or joint) for :data:`STOP_TIME`,
or on a non-finite torque, the controller stops: its torque ramps linearly from the
last one it commanded to zero over one period of its model's first flexible mode
(:func:`ramp_time`) and stays zero, and its state is frozen, until ``reset()``.  One
encoder is enough to go on: the other is predicted ("degraded").  A set without
encoders (the ideal full state, on which the gate does not run) never stops.

**Status.** ``"ok"``; ``"degraded"`` once any sample has been rejected since the reset
(with the first reason and its time); ``"stopped"`` (the reason and time of the stop).
:meth:`flexarm.control.lti.LinearController.status` returns it as a dict with
``state``, ``reason``, ``time`` and ``rejected_samples``; metrics.json records it as
``controller_status``.
"""

from __future__ import annotations

import math

import numpy as np

from . import kernel as ck

__all__ = ["STOP_TIME", "RAMP_TIME", "STUCK_TIME", "REACQUIRE_TIME",
           "gate_arrays", "jump_bounds", "ramp_time", "status_of", "STATES"]

#: s without a valid encoder sample before the safe stop (50 samples at 1 kHz): long
#: enough to ride out a dropped packet or a burst of them, short against the slowest
#: loop the encoders close (the LQG's integral at omega_1 / 2, 0.1 s for Table I)
STOP_TIME = 0.05
#: s of the stop's torque ramp to zero where the controller has no model to take it
#: from; a design's is one period of its model's first flexible (free-chain) mode,
#: 2 pi / omega_1 (0.21 s for Table I): a ramp of that length leaves that mode no
#: vibration (its spectrum, sinc(omega T / 2), is zero there), where a step to zero
#: would ring it as hard as a step of the same size
RAMP_TIME = 0.1
#: s a reading may repeat bit for bit, while its reference moves, before it is stuck:
#: one sample.  The motion test makes that safe: a live joint encoder repeats a count
#: while its reference moves 16 counts in one sample only if the hub error grows at
#: 0.1 rad/s, and each stale sample the servo chases at the sine's 12.6 rad/s is 13 mrad
STUCK_TIME = 0.001
#: s of consecutive jump rejections after which a channel is believed again
REACQUIRE_TIME = 0.05

STATES = {ck.STATE_OK: "ok", ck.STATE_DEGRADED: "degraded", ck.STATE_STOPPED: "stopped"}
_REASONS = {ck.REASON_NONFINITE: "non-finite sample", ck.REASON_RANGE: "beyond full scale",
            ck.REASON_JUMP: "jump larger than the model allows in one sample",
            ck.REASON_STUCK: "stuck"}


def jump_bounds(sensors, z_ref, model, torque_limit, sample_time: float):
    """(J, order) of each channel (module docstring): the encoders' bound on the second
    difference from the accelerations the torque limit allows on ``model``, the beam's
    channels' on the first difference from the reference's own measurement table
    ``z_ref`` (rows: samples).  Without a torque limit the encoders have no jump test."""
    z_ref = np.asarray(z_ref, float)
    J = np.full(sensors.size, math.inf)
    order = np.ones(sensors.size)
    noise = 6.0 * sensors.noise_std
    quanta = 4.0 * sensors.resolution
    peak = np.abs(z_ref).max(axis=0) if z_ref.shape[0] else np.full(sensors.size, math.inf)
    p = model.params
    for i, c in enumerate(sensors.channels):
        if c.kind in ("motor_encoder", "joint_encoder"):
            order[i] = 2.0
            if torque_limit:
                acc = (2.0 * torque_limit / p.motor_inertia if c.kind == "motor_encoder"
                       else 2.0 * p.gear_ratio * torque_limit / model.slow_inertia)
                J[i] = acc * sample_time**2 + 2.0 * quanta[i] + 2.0 * noise[i]
        else:
            J[i] = 2.0 * peak[i] + noise[i]
    return J, order


def ramp_time(model) -> float:
    """The safe stop's torque ramp for ``model``: one period of its first flexible
    free-chain mode (:data:`RAMP_TIME`'s comment)."""
    w = model.chain_frequencies()
    return 2.0 * math.pi / float(w[0]) if w.size and w[0] > 0 else RAMP_TIME


def gate_arrays(sensors, nz: int, m: int, sample_time: float, jump=None, Pz=None,
                period: int = 0, ramp: float = RAMP_TIME):
    """(gate, gpar, Pz, gs, st) of :func:`flexarm.control.kernel.block_step` for a block
    of ``m`` states reading ``nz`` channels of ``sensors`` (a SensorSet, or the ideal
    full state: no encoders, no range).  ``jump``: (bounds, orders) of
    :func:`jump_bounds` (None: no jump or stuck test); ``Pz`` (nz, m + nz): the
    prediction of each channel's deviation from the block state and the deviations
    accepted in the same sample (a row of zeros, or None for all: the last accepted
    deviation); ``period``: rows the tables repeat past their end (0: they hold their
    last row); ``ramp``: the safe stop's torque ramp, s."""
    gate = np.empty((nz, ck.GC_SIZE))
    gate[:, ck.GC_RANGE] = math.inf
    gate[:, ck.GC_JUMP] = math.inf
    gate[:, ck.GC_STUCK_N] = math.inf
    gate[:, ck.GC_STUCK_MOTION] = math.inf
    gate[:, ck.GC_ENCODER] = 0.0
    gate[:, ck.GC_PRED] = 0.0
    gate[:, ck.GC_ORDER] = 1.0
    rig = not getattr(sensors, "ideal", True)
    if rig:
        for i, c in enumerate(sensors.channels):
            # a reading at the rail is rejected: the bound sits a hair inside it
            gate[i, ck.GC_RANGE] = c.full_scale * (1.0 - 1e-9)
            gate[i, ck.GC_ENCODER] = float(c.kind in ("motor_encoder", "joint_encoder"))
        if jump is not None:
            J, order = jump
            gate[:, ck.GC_JUMP] = np.asarray(J, float)
            gate[:, ck.GC_ORDER] = np.asarray(order, float)
            gate[:, ck.GC_STUCK_N] = max(round(STUCK_TIME / sample_time), 1)
            gate[:, ck.GC_STUCK_MOTION] = 16.0 * sensors.resolution + 6.0 * sensors.noise_std
    gpar = np.zeros(ck.GP_SIZE)
    gpar[ck.GP_PERIOD] = float(period)
    gpar[ck.GP_STOP_N] = round(STOP_TIME / sample_time) if rig else 0.0
    gpar[ck.GP_RAMP_N] = round(ramp / sample_time)
    gpar[ck.GP_REACQ_N] = round(REACQUIRE_TIME / sample_time)
    gpar[ck.GP_ON] = 1.0 if rig else 0.0
    if Pz is None:
        Pz = np.zeros((nz, m + nz))
    else:
        Pz = np.ascontiguousarray(np.asarray(Pz, float).reshape(nz, m + nz))
        gate[:, ck.GC_PRED] = np.any(Pz != 0.0, axis=1)
    return gate, gpar, Pz, np.zeros((nz, ck.GS_SIZE)), np.zeros(ck.ST_SIZE)


def status_of(st, labels) -> dict:
    """The status dict of a controller's status array ``st`` (module docstring)."""
    state = int(st[ck.ST_STATE])
    reason_code = int(st[ck.ST_REASON])
    if state == ck.STATE_OK:
        reason, time = "", None
    else:
        time = float(st[ck.ST_TIME])
        if reason_code == ck.REASON_NO_ENCODER:
            reason = f"no valid encoder sample for {STOP_TIME * 1e3:g} ms"
        elif reason_code == ck.REASON_TORQUE:
            reason = "non-finite torque"
        else:
            ch = int(st[ck.ST_CHANNEL])
            name = labels[ch] if 0 <= ch < len(labels) else f"channel {ch}"
            reason = f"{name}: {_REASONS.get(reason_code, 'rejected')}"
    return {"state": STATES[state], "reason": reason, "time": time,
            "rejected_samples": int(st[ck.ST_REJECTED])}
