"""The plants a simulation integrates: the full flexible arm and the rigid slow model.

A plant wraps an :class:`flexarm.arm.ArmModel` and packs it into the flat arrays of the
compiled right-hand side (:mod:`flexarm.arm.kernel`).
"""

from __future__ import annotations

import numpy as np

from ..arm import ArmModel
from ..arm import kernel as pk
from .disturbance import Disturbance

__all__ = ["FlexiblePlant", "RigidPlant"]


class _Plant:
    rigid = False

    def __init__(self, model: ArmModel):
        self.model = model

    @property
    def name(self) -> str:
        return "rigid" if self.rigid else "flexible"

    @property
    def state_size(self) -> int:
        return self.model.layout.size

    def arrays(self):
        """The 17-tuple (sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm)
        of the compiled kernels (:mod:`flexarm.arm.kernel` documents every slot).

        ``pm``, ``pphi``, ``pD`` are the mass points of the ``"stiffened"`` model
        (:attr:`ArmModel.kernel_points`), ``pb``, ``pS`` its quartic bending energy
        (:attr:`ArmModel.kernel_bending`: bending points or their compressed form, one of
        them empty); ``em``, ``et``, ``er`` the ``"elastica"`` link on its nodes and ``ex``,
        ``ez`` its scratch.  The slots of the other kinds are empty arrays of the same
        dimensions, so that every kind types the same tuple and the loop compiles once.
        ``wk`` is the kernel's scratch space and ``nm`` the size marker
        (``flexarm.arm.kernel.size_marker``).  Build one tuple per simulation: the kernel
        writes into ``wk``, ``ex`` and ``ez``.
        """
        m = self.model
        p = m.params
        n = m.n_modes
        link = m.link
        kind = pk.KIND_QUADRATIC if self.rigid else link.kernel_kind
        sp = np.zeros(pk.SP_SIZE)
        sp[pk.SP_JM] = p.motor_inertia
        sp[pk.SP_K] = p.gear_stiffness
        sp[pk.SP_N] = p.gear_ratio
        sp[pk.SP_I0] = m.I0
        sp[pk.SP_CJ] = p.joint_damping
        sp[pk.SP_CM] = p.motor_damping
        sp[pk.SP_MS] = m.slow_inertia
        sp[pk.SP_RIGID] = 1.0 if self.rigid else 0.0
        sp[pk.SP_HH] = float(m.h @ m.h)
        sp[pk.SP_KIND] = float(kind)
        if kind == pk.KIND_STIFFENED:
            pm, pphi, pD = (np.ascontiguousarray(a, dtype=float) for a in m.kernel_points)
            pb, pS = (np.ascontiguousarray(a, dtype=float) for a in m.kernel_bending)
        else:
            pm, pphi, pD = np.zeros(0), np.zeros((0, n)), np.zeros((0, n, n))
            pb, pS = np.zeros((0, 2 * n + 1)), np.zeros((0, n, n))
        nq = 0
        if kind == pk.KIND_ELASTICA:
            Q = link.quadrature
            nq = Q.size
            # W = R^T R: W is SPD (a Gram matrix of the nodes' integration rows, S regular)
            R = np.linalg.cholesky(Q.W).T
            em, et, er = (np.ascontiguousarray(a, dtype=float) for a in (Q.dM, Q.P, R.T))
        else:
            em, et, er = np.zeros((0, 0)), np.zeros((0, n + 1)), np.zeros((0, 0))
        ex, ez = np.zeros((nq, 2 * n + 4)), np.zeros((nq, 2 * n + 4))
        return (sp, m.h.copy(), m.omega2.copy(), m.modal_c.copy(),
                np.ascontiguousarray(m.C), pm, pphi, pD, pb, pS, em, et, er, ex, ez,
                np.zeros(pk.scratch_size(n, nq)), pk.size_marker(n))

    def rhs(self, t, x, tau_m, disturbance=None):
        """dx/dt through the compiled kernel (for tests and solve_ivp references)."""
        d = Disturbance() if disturbance is None else disturbance
        out = np.empty(self.state_size)
        pk.rhs(float(t), np.asarray(x, float), float(tau_m), *self.arrays(), d.kernel(),
               d.entry_code, out)
        return out

    @property
    def max_frequency(self) -> float:
        if self.rigid:
            return 0.0
        # margin for the stiffening of the top mode at speed is negligible (< 0.1 %)
        return self.model.max_frequency


class FlexiblePlant(_Plant):
    """The full nonlinear n-mode plant of :class:`ArmModel`."""


class RigidPlant(_Plant):
    """The slow model (eq. 22): rigid arm with the motor inertia reflected, q = 0."""

    rigid = True
