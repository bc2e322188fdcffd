"""Shared by the sympy re-derivations: Lagrange's equations M ddq = f from T, V and the
Rayleigh function, and numeric accelerations from them."""

import numpy as np
import sympy as sp


def numeric_accelerations(M, f, args, values):
    """acc(state, tau_M, tau_J) solving M ddq = f with the modal integrals substituted."""
    fM = sp.lambdify(args, M.xreplace(values), "numpy")
    ff = sp.lambdify(args, f.xreplace(values), "numpy")

    def acc(state, tau_M, tau_J):
        a = [*state, tau_M, tau_J]
        return np.linalg.solve(np.array(fM(*a), float), np.array(ff(*a), float).ravel())

    return acc


def lagrange_equations(T, V, R, force, Q, Qd):
    """(M, f) of d/dt dT/dv - dT/dq + dV/dq + dR/dv = force, as M a = f.

    d/dt dT/dv_k = sum_j d2T/dv_k dv_j a_j + sum_j d2T/dv_k dq_j v_j (T has no explicit t).
    """
    nd = len(Q)
    M = sp.Matrix(nd, nd, lambda r, c: sp.diff(T, Qd[r], Qd[c]))
    f = sp.Matrix([force[k] - sum(sp.diff(T, Qd[k], Q[j]) * Qd[j] for j in range(nd))
                   + sp.diff(T, Q[k]) - sp.diff(V, Q[k]) - sp.diff(R, Qd[k])
                   for k in range(nd)])
    return M, f
