"""The composite controller: slow law plus fast feedback, then the torque limit."""

from __future__ import annotations

from ..errors import DesignError
from . import kernel as ck
from .fast import FastFeedback
from .laws import _Compiled

__all__ = ["Composite"]


class Composite(_Compiled):
    """tau = tau_bar(slow law) + tau_f(fast feedback), then the optional torque limit."""

    def __init__(self, slow: _Compiled, fast: FastFeedback | None, torque_limit=None):
        if not isinstance(slow, _Compiled) or isinstance(slow, Composite):
            raise DesignError("Composite needs a built-in slow law (SMC, FuzzySMC, PD, ...)")
        limit = slow.torque_limit if torque_limit is None else torque_limit
        super().__init__(slow.model, slow.reference, slow.sample_time, limit)
        self.slow = slow
        self.fast = fast
        self._cp = slow._cp.copy()
        self._cp[ck.CP_TAUMAX] = 0.0 if self.torque_limit is None else self.torque_limit
        self._ctab = slow._ctab
        self._grid = slow._grid
        if fast is not None:
            if fast.model.n_modes != slow.model.n_modes:
                raise DesignError("the fast feedback and the slow law use models with "
                                  "different n_modes")
            self._cp[ck.CP_FAST] = 1.0
            self._kf = fast.gain_physical.copy()
            self._aq = fast.sp.quasi_steady_coefficients.copy()
        self.reset()

    def settings(self):
        d = {"type": "composite", "slow": self.slow.settings(),
             "torque_limit": self.torque_limit}
        if self.fast is not None:
            d["fast"] = self.fast.settings()
        return d
