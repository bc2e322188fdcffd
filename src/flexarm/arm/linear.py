"""The arm linearised: state-space matrices and the chain's natural frequencies."""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["linearize", "chain_frequencies"]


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
