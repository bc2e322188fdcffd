r"""A stiff hub servo: the joint encoder's error with two integrals, damped by the motor
encoder's rate, on top of the model-based feedforward table.

The plant seen from the torque, below the first clamped beam frequency, is the rigid arm
:math:`M_s\ddot e = N u + d` (:math:`M_s` the slow inertia, hub side).  The law

.. math::

    N v_k = -\left(K_d\,\frac{m_k - m_{k-1}}{T_s} + K_p e_k + K_i I_k + K_{ii} I\!I_k\right),
    \qquad I_{k+1} = I_k + T_s e_k, \quad I\!I_{k+1} = I\!I_k + T_s I_k,

with :math:`e` the joint encoder's error :math:`\theta_J - \theta_J^{ref}` and :math:`m`
the motor encoder's :math:`(\theta_M - \theta_M^{ref})/N`, places the four poles of that
rigid loop at :math:`s = -\omega_0`:

.. math::

    K_d = 4 M_s\omega_0,\quad K_p = 6 M_s\omega_0^2,\quad K_i = 4 M_s\omega_0^3,\quad
    K_{ii} = M_s\omega_0^4 .

Why this and not more of the LQG: the hub error a payload change leaves is the beam's
reaction the feedforward did not plan for, a torque at the hub at the reference's
harmonics.  The error is that torque over the loop's stiffness there.  At 3 x 1 Hz that
stiffness is mostly the integrals' :math:`K_i/\omega + K_{ii}/\omega^2`, growing as
:math:`\omega_0^3` to :math:`\omega_0^4`.  The loop does not read the beam, so it does
not pull an off-nominal beam toward the controller's model.  The two integrals
follow a disturbance that is a ramp in torque (the estimator of the LQG uses the same
order, m = 2).  The rate comes from the motor encoder, 100 x finer on the output
side than the joint encoder; differencing it is the only derivative in the loop.
:math:`\omega_0` is the caller's here; with a plug-in internal model
(:mod:`flexarm.control.reference_shift`) the rig's servo feedback chooses it by a rule
(:func:`flexarm.control.rig.design_rig`, ``feedback="servo"``).  A stiff hub makes the
beam's modes its clamped modes, which this loop does not damp; on the many-mode plant the
second one goes unstable above about 80 rad/s (``docs/rig.md``, "A stiff hub servo" and
"The servo feedback").

The block is an ordinary :class:`~flexarm.control.lti.LinearController` (compiled, and
``step()`` from Python).  Back-calculation anti-windup bleeds the first integral by the
saturated part of the torque, at the fraction ``anti_windup`` per sample.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError

__all__ = ["hub_gains", "hub_loop_blocks"]


def hub_gains(slow_inertia: float, omega_0: float) -> tuple[float, float, float, float]:
    """(K_d, K_p, K_i, K_ii), hub side, of the four poles at -omega_0 on M_s s^2."""
    J, w = float(slow_inertia), float(omega_0)
    return 4 * J * w, 6 * J * w**2, 4 * J * w**3, J * w**4


def hub_loop_blocks(model, sensors, omega_0: float, sample_time: float,
                    anti_windup: float = 0.0):
    """(A, B, Bw, C, D) of the hub servo for ``sensors`` (module docstring).

    Needs a joint encoder (the error) and a motor encoder (the rate); refused otherwise.
    Block state (I, II, m_prev); its input is z - z_ref, all channels."""
    if sensors.ideal:
        raise ConfigError("the hub servo reads the rig's encoders, not the ideal full "
                          "state: give it a SensorSet with a joint and a motor encoder")
    kinds = [ch.kind for ch in sensors.channels]
    missing = [k for k in ("joint_encoder", "motor_encoder") if k not in kinds]
    if missing:
        raise ConfigError("the hub servo needs a joint encoder and a motor encoder in "
                          "[sensors]; missing: " + ", ".join(missing))
    if not (np.isfinite(omega_0) and omega_0 > 0):
        raise ConfigError(f"hub loop omega_0 = {omega_0!r}; allowed: a rate > 0 rad/s")
    j, m = kinds.index("joint_encoder"), kinds.index("motor_encoder")
    N = model.params.gear_ratio
    Ts = float(sample_time)
    Kd, Kp, Ki, Kii = (g / N for g in hub_gains(model.slow_inertia, omega_0))
    p = len(kinds)
    A = np.array([[1.0, 0.0, 0.0], [Ts, 1.0, 0.0], [0.0, 0.0, 0.0]])
    B = np.zeros((3, p))
    B[0, j] = Ts
    B[2, m] = 1.0 / N
    C = np.array([[-Ki, -Kii, Kd / Ts]])
    D = np.zeros((1, p))
    D[0, j] = -Kp
    D[0, m] = -Kd / (Ts * N)
    Bw = np.zeros(3)
    if anti_windup:
        # I+ += g (w - v) / K_i: the integral gives back the torque the limit took
        g = float(anti_windup) / Ki
        A[0] -= g * C[0]
        B[0] -= g * D[0]
        Bw[0] = g
    return A, B, Bw, C, D
