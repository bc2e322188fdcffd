"""The arm linearised: state-space matrices, a python-control model with the rig's
outputs, and the chain's natural frequencies."""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["linearize", "chain_frequencies", "statespace", "channel_zeros"]


def linearize(model, x0=None, tau_M: float = 0.0, tau_J: float = 0.0):
    """State-space (A, B) of dx/dt = f(x, tau_M) about (x0, tau_M).

    Uses complex-step differentiation, exact to rounding (no step-size trade-off).
    B has one column, the motor torque.
    """
    x0 = model.rest_state() if x0 is None else np.asarray(x0, dtype=float)
    ns = model.layout.size
    hstep = 1e-30
    A = np.empty((ns, ns))
    for j in range(ns):
        xc = x0.astype(complex)
        xc[j] += 1j * hstep
        A[:, j] = model.rhs(0.0, xc, tau_M, tau_J).imag / hstep
    B = (model.rhs(0.0, x0.astype(complex), tau_M + 1j * hstep, tau_J).imag / hstep)
    return A, B.reshape(-1, 1)


def chain_frequencies(model, motor_locked: bool = False, hub_speed: float = 0.0):
    """Undamped natural frequencies (rad/s) of the whole chain, ascending.

    Free chain: the rigid-body mode (0 rad/s) is left out.  With the motor locked,
    theta_M is held at zero.  ``hub_speed`` linearises about a steady spin, where
    the modal stiffness becomes Omega^2 - hub_speed^2 C (softening for "paper",
    stiffening for both stiffened models: the linearisation of "stiffened" about
    q = 0 is that of its second-order expansion, C = M_u - G).
    """
    M = model.mass_matrix(model.rest_state())
    K = model.stiffness_matrix()
    K[2:, 2:] -= hub_speed**2 * model.C
    if motor_locked:
        M, K = M[1:, 1:], K[1:, 1:]
    w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
    if not motor_locked:
        # the rigid-body mode is the eigenvalue nearest zero, not the smallest: above
        # the paper model's softening limit a flexible mode goes negative (unstable)
        w2 = np.delete(w2, np.argmin(np.abs(w2)))
    w2 = np.sort(w2)
    return np.sign(w2) * np.sqrt(np.abs(w2))


def statespace(model, x0=None, tau_M: float = 0.0, outputs=None, sample_time=None,
               strain_position: float = 0.0):
    r"""The arm linearised about (x0, tau_M) as a python-control ``StateSpace``.

    .. math::

        \dot x = A x + B\tau_M, \qquad y = C x + D\tau_M

    (deviations from the operating point), with (A, B) of :func:`linearize` and (C, D)
    the complex-step derivatives of :func:`flexarm.arm.outputs.output_function`: exact to
    rounding for every output, the tip acceleration included.  The states are named as in
    :class:`flexarm.arm.state.StateLayout` (``theta_M``, ``theta_J``, ``q_1``...,
    ``dtheta_M``, ``dtheta_J``, ``dq_1``...), the input ``tau_M``, the outputs after
    ``outputs`` (default :data:`flexarm.arm.outputs.OUTPUTS`: motor and joint angle, rad;
    tip deflection, m; root strain; tip acceleration normal to the beam, m/s^2).

    With ``sample_time`` (s) the zero-order-hold discretisation at that period is
    returned (``control.c2d``), as a sampled controller sees the plant.
    """
    import control

    from .outputs import OUTPUTS, output_function

    names = tuple(OUTPUTS if outputs is None else outputs)
    x0 = model.rest_state() if x0 is None else np.asarray(x0, dtype=float)
    A, B = linearize(model, x0, tau_M)
    y = output_function(model, names, strain_position)
    ns, ny = x0.size, len(names)
    hstep = 1e-30
    C = np.empty((ny, ns))
    for j in range(ns):
        xc = x0.astype(complex)
        xc[j] += 1j * hstep
        C[:, j] = y(xc, tau_M).imag / hstep
    D = (y(x0.astype(complex), tau_M + 1j * hstep).imag / hstep).reshape(ny, 1)
    sys = control.ss(A, B, C, D, states=model.layout.names(), inputs=["tau_M"],
                     outputs=list(names), name=f"arm (n = {model.n_modes}, "
                     f"{model.nonlinearity})")
    if sample_time is None:
        return sys
    return control.c2d(sys, float(sample_time), "zoh")


def channel_zeros(model, outputs=None, x0=None) -> dict:
    """Finite transmission zeros (rad/s, complex) of each channel tau_M -> output.

    Sorted by magnitude.  Zeros at infinity (the channel's relative degree) come out of
    the generalised eigenvalue problem as huge numbers; those above 1e3 times the fastest
    pole are dropped, and those within 1e-6 of it of the origin set to 0.  The motor and
    joint channels have all their zeros on the imaginary axis, interlacing the poles (the
    motor-locked chain, the clamped beam); the tip accelerometer's include a real pair,
    non-minimum phase.
    """
    sys = statespace(model, x0, outputs=outputs)
    fastest = np.abs(sys.poles()).max()
    out = {}
    for i, name in enumerate(sys.output_labels):
        z = np.asarray(sys[i, 0].zeros(), complex)
        z = z[np.abs(z) < 1e3 * fastest]
        # zeros at the origin (cancelling the rigid-body poles) come out at rounding level
        z[np.abs(z) < 1e-6 * fastest] = 0.0
        # and those on the imaginary axis with a rounding-level real part
        z.real[np.abs(z.real) < 1e-9 * fastest] = 0.0
        out[name] = z[np.lexsort((z.real, z.imag, np.round(np.abs(z), 9)))]
    return out
