"""Shared by the sympy re-derivations: numeric accelerations from symbolic M ddq = f."""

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
