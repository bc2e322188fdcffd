r"""A compiled block that runs any discrete linear controller, with feedforward tables.

.. math::

    e_k = z_k - z^{ref}_k, \qquad v_k = C_c\xi_k + D_c e_k, \qquad
    \tau_k = \mathrm{sat}(\tau^{ff}_k + v_{k,0} + \text{law}_k),

    \xi_{k+1} = A_c\xi_k + B_c e_k + B_w(\tau_k - \tau^{ff}_k) .

:math:`z_k` is the measurement vector (the rig's channels, :class:`flexarm.arm.SensorSet`,
or the ideal full state), :math:`z^{ref}, \tau^{ff}` and the reference state
:math:`x^{ref}` are per-sample tables (a feedforward plan; the last row holds past the
end).  The input :math:`B_w` lets an observer use the torque actually commanded, after
the limit (anti-windup).  Rows of :math:`v` past the first, if any, are an estimate of the
state's deviation from :math:`x^{ref}`; a built-in nonlinear law (``law``) then runs on
:math:`x^{ref}_k + v_{k,1:}` instead of on the measured state: that is how the paper's
composite runs on estimated states.

The controller is data, not code: a Kalman filter with an LQR, a controller designed in
python-control (:meth:`LinearController.from_statespace`), or any other discrete LTI
system runs in the same compiled block (:func:`flexarm.control.kernel.block_step`), in
flexarm's loop and sample by sample from plain Python (:meth:`LinearController.step`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError, DesignError
from . import kernel as ck
from .faults import gate_arrays, ramp_time, status_of
from .laws import _Compiled

__all__ = ["LinearController", "Feedforward"]


class Feedforward:
    """Per-sample tables: torque ``tau`` (N,), reference state ``x`` (N, ns) and the
    reference's own measurement ``z`` (N, nz); each may be empty (zero).  ``friction``
    (N,): the planned motion's direction in [-1, 1], along which the block adds its
    friction estimate (:mod:`flexarm.control.friction`); zero by default."""

    def __init__(self, tau=None, x=None, z=None, note: str = "", friction=None):
        self.tau = np.zeros(0) if tau is None else np.ascontiguousarray(tau, float).ravel()
        self.x = None if x is None else np.ascontiguousarray(np.atleast_2d(x), float)
        self.z = None if z is None else np.ascontiguousarray(np.atleast_2d(z), float)
        self.friction = (None if friction is None
                         else np.ascontiguousarray(friction, float).ravel())
        if self.friction is not None and self.friction.shape != self.tau.shape:
            raise ConfigError(f"feedforward friction direction has {self.friction.size} rows; "
                              f"the torque table has {self.tau.size}")
        self.note = note

    def torque_table(self) -> np.ndarray:
        """(N, 2): the torque and the friction direction, the block's ``tff``."""
        f = np.zeros_like(self.tau) if self.friction is None else self.friction
        return np.ascontiguousarray(np.column_stack([self.tau, f]))

    def tables(self, nz: int, ns: int):
        x = np.zeros((0, ns)) if self.x is None else self.x
        z = np.zeros((0, nz)) if self.z is None else self.z
        if x.shape[1] != ns:
            raise ConfigError(f"feedforward reference state has {x.shape[1]} columns; the "
                              f"model has {ns} states")
        if z.shape[1] != nz:
            raise ConfigError(f"feedforward reference measurement has {z.shape[1]} columns; "
                              f"the sensors give {nz}")
        return self.torque_table(), z, x


class LinearController(_Compiled):
    """Any discrete LTI controller (module docstring), with feedforward and torque limit.

    Parameters
    ----------
    model : ArmModel
        The controller's model (for the state layout of ``x_ref`` and of a law).
    A, B, C, D : array_like
        The block: state (m), input the measurement deviation (nz), output the torque
        (row 0) and optionally a state-estimate deviation (rows 1..ns).
    sample_time : float
    measurement : Sensor or SensorSet
        What the controller reads (its design depends on it): ``simulate`` measures with
        it unless told otherwise, and refuses a different layout.
    Bw : array_like, optional
        Input of the commanded torque's deviation from the feedforward (m,).
    feedforward : Feedforward, optional
    torque_limit : float, optional
        |tau| limit, N m (1.91 for the rig's motor).
    law : built-in controller, optional
        A nonlinear law (SMC, FuzzySMC, Composite, ...) run on the state estimate; C must
        then have 1 + ns rows.
    reference : Reference, optional
        What the run is measured against (recorded with it, and what a law tracks); by
        default the law's own, or none.
    """

    def __init__(self, model, A, B, C, D, sample_time, measurement, Bw=None, feedforward=None,
                 torque_limit=None, law=None, name: str = "linear", reference=None):
        ref = reference if reference is not None else (
            law.reference if law is not None else None)
        super().__init__(model, ref, sample_time, torque_limit)
        self.measurement = measurement
        nz = measurement.size if not measurement.ideal else model.layout.size
        ns = model.layout.size
        A = np.asarray(A, float)
        A = A.reshape(0, 0) if A.size == 0 else np.atleast_2d(A)
        m = A.shape[0]
        if A.shape != (m, m):
            raise DesignError(f"controller.A must be square; it is {A.shape}")
        B = np.asarray(B, float).reshape(m, nz)
        C = np.atleast_2d(np.asarray(C, float))
        D = np.asarray(D, float).reshape(C.shape[0], nz)
        if C.shape[1] != m:
            raise DesignError(f"controller.C has {C.shape[1]} columns; the block has {m} states")
        if C.shape[0] not in (1, 1 + ns):
            raise DesignError(f"controller.C has {C.shape[0]} rows: 1 (the torque) or 1 + "
                              f"{ns} (the torque and a state estimate)")
        if law is not None and C.shape[0] != 1 + ns:
            raise DesignError("a law on estimated states needs C with 1 + ns rows (the "
                              "state estimate)")
        for key, arr in (("A", A), ("B", B), ("C", C), ("D", D)):
            if not np.all(np.isfinite(arr)):
                raise DesignError(f"controller.{key} has non-finite entries")
        self.A, self.B, self.C, self.D = (np.ascontiguousarray(a) for a in (A, B, C, D))
        self.Bw = (np.zeros(m) if Bw is None else
                   np.ascontiguousarray(np.asarray(Bw, float).reshape(m)))
        self.feedforward = Feedforward() if feedforward is None else feedforward
        self._tff, self._zref, self._xref = self.feedforward.tables(nz, ns)
        self.law = law
        self.name = name
        if law is not None:
            if not isinstance(law, _Compiled) or isinstance(law, LinearController):
                raise DesignError("LinearController's law must be a built-in law")
            self._cp = law._cp.copy()
            self._cp[ck.CP_TAUMAX] = 0.0   # one limit, on the total
            self._kf, self._aq, self._ctab, self._grid = law._kf, law._aq, law._ctab, law._grid
        else:
            self._cp[ck.CP_CODE] = ck.SLOW_NONE
        self._xc = np.zeros(m)
        #: what step(t, z) does past the tables' end: "hold" their last row, "wrap"
        #: (repeat their last period) or "refuse" (a one-line error)
        self.past_end = "hold"
        self.configure_gate()

    def configure_gate(self, jump=None, Pz=None, period: int = 0,
                       past_end: str | None = None) -> None:
        """The measurement gate and safe stop (:mod:`flexarm.control.faults`): ``jump``
        the per-channel jump bounds (None: no jump or stuck test), ``Pz`` the block's
        prediction of each channel's deviation (None: the last accepted one), ``period``
        the rows the tables repeat past their end."""
        nz = self.B.shape[1]
        (self._gate, gpar, self._Pz, self._gs, self._st) = gate_arrays(
            self.measurement, nz, self.A.shape[0], self.sample_time, jump, Pz, period,
            ramp_time(self.model))
        # the gate owns gpar's first GP_FMAX slots; the friction compensation's follow
        if getattr(self, "_gpar", None) is None:
            self._gpar = gpar
        else:
            self._gpar[:ck.GP_FMAX] = gpar[:ck.GP_FMAX]
        self._new_status()
        if past_end is not None:
            self.past_end = past_end
        self.reset()

    def configure_friction(self, friction_max: float, memory: float, omega_e: float,
                           level_var: float, disturbance_var: float) -> None:
        """The friction compensation of :mod:`flexarm.control.friction`: the bound
        ``friction_max`` (N m, 0: off), the estimator's memory (s), the disturbance
        class's frequency (rad/s) and the initial variances of the level and of the
        disturbance's quadratures (N^2 m^2)."""
        g = self._gpar
        g[ck.GP_FMAX] = friction_max
        g[ck.GP_FLAMBDA] = float(np.exp(-self.sample_time / memory)) if memory > 0 else 1.0
        g[ck.GP_FOMEGA] = omega_e
        g[ck.GP_FP0] = level_var
        g[ck.GP_FP0E] = disturbance_var
        self.reset()

    def configure_payload(self, family, m0: float, std0: float, memory: float,
                          plans=None) -> None:
        """Online payload identification (:mod:`flexarm.control.payload`) in the
        compiled block: the family's predictions go into the torque table's columns
        after the first two, one row per sample (the family must cover the table), the
        estimate is logged per sample.  ``plans``
        (:class:`flexarm.control.payload_adaptation.PayloadPlans`): at their switch
        sample the block moves its tables onto the estimate's plan; their changes go
        into the columns after the family's, per member the torque's and then each
        channel's."""
        m = np.asarray(family.masses, float)
        n = self._tff.shape[0]
        if family.z.shape[1] < n:
            raise ConfigError(f"payload family covers {family.z.shape[1]} samples; the "
                              f"controller's tables have {n}")
        cols = family.z[:, :n, :].transpose(1, 0, 2).reshape(n, 2 * m.size)
        blocks = [self._tff[:, :2], cols]
        g = self._gpar
        g[ck.GP_AD_N] = 0.0
        if plans is not None:
            nz = self._zref.shape[1]
            M = plans.masses.size
            if plans.dtau.shape != (n, M) or plans.dz.shape != (n, M, nz):
                raise ConfigError(f"payload plans have {plans.dtau.shape[0]} rows and "
                                  f"{plans.dz.shape[2]} channels; the controller's tables "
                                  f"have {n} and {nz}")
            if not 1 <= M <= ck.AD_MAX:
                raise ConfigError(f"payload plans: {M} members, allowed 1 to {ck.AD_MAX}")
            blocks.append(np.concatenate([plans.dtau[:, :, None], plans.dz], axis=2)
                          .reshape(n, M * (1 + nz)))
            g[ck.GP_AD_N], g[ck.GP_AD_K] = M, plans.k_switch
            g[ck.GP_AD_COL], g[ck.GP_AD_NZ] = 2 + 2 * m.size, nz
            g[ck.GP_AD_LO], g[ck.GP_AD_HI] = plans.design_range
            g[ck.GP_AD_MASS:ck.GP_AD_MASS + M] = plans.masses
            g[ck.GP_AD_SEG:ck.GP_AD_SEG + M] = plans.segments
        self._plans = plans
        self._tff = np.ascontiguousarray(np.column_stack(blocks))
        g[ck.GP_PAY_N] = m.size
        g[ck.GP_PAY_LO], g[ck.GP_PAY_DM] = m[0], family.spacing
        g[ck.GP_PAY_CS], g[ck.GP_PAY_CA] = family.channels
        g[ck.GP_PAY_SS], g[ck.GP_PAY_SA] = family.sigma
        g[ck.GP_PAY_LAM] = float(np.exp(-self.sample_time / memory)) if memory > 0 else 1.0
        g[ck.GP_PAY_M0], g[ck.GP_PAY_P0] = m0, std0**2
        g[ck.GP_PAY_COL] = 2
        g[ck.GP_PAY_LOG] = n
        self._payload_range = family.design_range or (float(m[0]), float(m[-1]))
        self._new_status()
        self.reset()

    def _new_status(self) -> None:
        """The status array: the block's status, then the payload identifier's log (with
        GP_PAY_LOG > 0), then the planned stop's state (with GP_SP > 0)."""
        g = self._gpar
        n = ck.ST_SIZE + 2 * int(g[ck.GP_PAY_LOG])
        g[ck.GP_SP_ST] = n
        if g[ck.GP_SP] > 0:
            n += ck.stop_state_size(int(g[int(g[ck.GP_SP]) + ck.SP_M]))
        self._st = np.zeros(n)

    def configure_stop(self, design) -> None:
        """The planned stop on friction (:mod:`flexarm.control.friction_stop`) in the
        compiled block, from its :class:`~flexarm.control.friction_stop.StopDesign`
        (None: off).  Needs :meth:`configure_friction` and :meth:`configure_stuck`."""
        g = self._gpar[:ck.GP_SIZE].copy()
        g[ck.GP_SP] = 0.0
        if design is not None:
            arrays = [design.frequencies, design.shift, design.to_modal,
                      design.Ad, design.B0, design.B1, design.C, design.D, design.R,
                      design.Q, design.P0, design.gains]
            head = np.zeros(ck.SP_HEAD)
            head[ck.SP_M] = design.frequencies.size
            head[ck.SP_NC] = design.cancelled
            head[ck.SP_STEPS] = design.steps
            head[ck.SP_SPACING] = design.spacing
            head[ck.SP_SETTLE] = design.settle_time
            head[ck.SP_J] = design.motor_inertia
            head[ck.SP_N] = design.gear_ratio
            head[ck.SP_NCH] = len(design.channels)
            head[ck.SP_MENC] = design.motor_channel
            if len(design.channels) > ck.SP_CHMAX:
                raise DesignError(f"planned stop: {len(design.channels)} chain channels, "
                                  f"at most {ck.SP_CHMAX}")
            head[ck.SP_CH:ck.SP_CH + len(design.channels)] = design.channels
            head[ck.SP_WAIT] = design.wait
            o = ck.SP_HEAD
            for slot, arr in zip(range(ck.SP_OW, ck.SP_OG + 1), arrays, strict=True):
                head[slot] = o
                o += np.asarray(arr).size
            g[ck.GP_SP] = ck.GP_SIZE
            g = np.concatenate([g, head] + [np.asarray(a, float).ravel() for a in arrays])
        self._gpar = g
        self._new_status()
        self.reset()

    @property
    def stop_status(self) -> dict | None:
        """The planned stop since the last reset: pulses made, rounds begun, and the
        friction levels its steps showed (N m, by direction); None without it."""
        g = self._gpar
        if g[ck.GP_SP] == 0:
            return None
        s0 = int(g[ck.GP_SP_ST])
        st = self._st
        return {"pulses": int(st[s0 + ck.SS_NPULSE]), "rounds": int(st[s0 + ck.SS_ROUND]),
                "levels_Nm": [float(st[s0 + ck.SS_LEVP]), float(st[s0 + ck.SS_LEVN])]}

    @property
    def identifies_payload(self) -> bool:
        return bool(self._gpar[ck.GP_PAY_N] > 0)

    @property
    def payload_estimate(self) -> float:
        """The payload identifier's estimate now (kg), inside its family's range."""
        g = self._gpar
        hi = g[ck.GP_PAY_LO] + (g[ck.GP_PAY_N] - 1) * g[ck.GP_PAY_DM]
        return float(min(max(self._st[ck.ST_PAY_M], g[ck.GP_PAY_LO]), hi))

    @property
    def payload_std(self) -> float:
        """Its standard deviation (kg), the fit's covariance scaled by its residuals."""
        st = self._st
        return float(ck.payload_std(st[ck.ST_PAY_P], st[ck.ST_PAY_R2], st[ck.ST_PAY_NN]))

    @property
    def payload_out_of_range(self) -> bool:
        """Whether the fit places the payload outside the design's range (by 1 % of its
        span and three standard deviations)."""
        return ck.payload_outside(self._st[ck.ST_PAY_M], *self._payload_range,
                                  self.payload_std)

    @property
    def payload_adaptation(self) -> dict | None:
        """The adaptation's state (None without plans): ``state`` "pending" (before the
        switch), "adapted", "outside the design range" or "between segments" (the
        estimate in the band of an internal resonance, where no plan is interpolated);
        the estimate it switched at and the members and weights it uses."""
        if self._gpar[ck.GP_AD_N] == 0:
            return None
        st = self._st
        state = {ck.AD_PENDING: "pending", ck.AD_ADAPTED: "adapted",
                 ck.AD_OUTSIDE: "outside the design range",
                 ck.AD_BETWEEN: "between segments"}[int(st[ck.ST_AD_STATE])]
        out = {"state": state, "switch_s": self._plans.k_switch * self.sample_time}
        if state != "pending":
            out["estimate_kg"] = float(st[ck.ST_AD_M])
        if state == "adapted":
            j0, nw = int(st[ck.ST_AD_J0]), int(st[ck.ST_AD_NW])
            out["members_kg"] = [float(v) for v in self._plans.masses[j0:j0 + nw]]
            out["weights"] = [float(v) for v in st[ck.ST_AD_W:ck.ST_AD_W + nw]]
        return out

    def payload_history(self, n_samples: int):
        """(estimate, std) per sample (kg) of the first ``n_samples`` samples since the
        reset; past the table the last value holds."""
        n_log = int(self._gpar[ck.GP_PAY_LOG])
        log = self._st[ck.ST_SIZE:ck.ST_SIZE + 2 * n_log].reshape(n_log, 2)
        k = np.minimum(np.arange(n_samples), n_log - 1)
        return log[k, 0].copy(), log[k, 1].copy()

    def configure_stuck(self, disturbance_states: tuple, integral_states: tuple,
                        motor_channel: int, still_samples: int,
                        friction_floor: float) -> None:
        """The stuck motor at rest (:mod:`flexarm.control.friction`): the block's
        disturbance states (first, count) and integral states (first, count), the motor
        encoder's channel (-1: none), the samples it must read the same value, and the
        friction estimate (N m) above which a still motor is taken as held by friction
        (the integral then pauses too)."""
        g = self._gpar
        g[ck.GP_D0], g[ck.GP_DN] = disturbance_states
        g[ck.GP_Z0], g[ck.GP_ZN] = integral_states
        g[ck.GP_MENC] = motor_channel
        g[ck.GP_STILL_N] = still_samples
        g[ck.GP_FTRUST] = friction_floor
        g[ck.GP_TS] = self.sample_time
        self.reset()

    @property
    def stuck_samples(self) -> int:
        """Samples since the last reset spent stuck at rest (the estimator paused)."""
        return int(self._st[ck.ST_STUCK])

    @property
    def friction_estimate(self) -> float:
        """The friction level (N m, motor side) the block now adds along the plan."""
        return float(self._st[ck.ST_FHAT])

    @property
    def status(self) -> dict:
        """The controller's status since the last reset (:mod:`flexarm.control.faults`):
        ``state`` ("ok", "degraded", "stopped"), ``reason``, ``time`` (s) and
        ``rejected_samples``."""
        labels = ([c.kind for c in self.measurement.channels] if not self.measurement.ideal
                  else self.measurement.labels(self.model))
        return status_of(self._st, labels)

    @property
    def table_samples(self) -> int:
        """Samples the feedforward tables cover (0: none)."""
        return max(self._tff.shape[0], self._zref.shape[0], self._xref.shape[0])

    def check_horizon(self, n_samples: int) -> None:
        """Refuse a run of ``n_samples`` past the tables' end when the design cannot say
        what its reference does there (``past_end = "refuse"``)."""
        n = self.table_samples
        if self.past_end == "refuse" and n and n_samples > n:
            raise ConfigError(
                f"simulation.duration = {n_samples * self.sample_time:g} s runs past the "
                f"controller's feedforward table ({(n - 1) * self.sample_time:g} s), and its "
                "periodic reference has no whole number of samples per period to repeat: "
                "design it for the run's duration")

    @classmethod
    def from_statespace(cls, sys, model, measurement, feedforward=None, torque_limit=None,
                        law=None, name: str = "statespace"):
        """A python-control discrete ``StateSpace`` as the block.

        Its inputs are the measurement channels, in the order of ``measurement`` (by
        label when the system is labelled), plus optionally a last input named
        ``"tau"``: the commanded torque's deviation from the feedforward.  Its outputs
        are the torque and, optionally, ns state-estimate deviations.  ``sys.dt`` is the
        sample time.
        """
        dt = getattr(sys, "dt", None)
        if not dt or dt is True:
            raise DesignError("the controller must be a discrete StateSpace with a sample "
                              "time (dt > 0), e.g. from control.c2d or control.dlqe")
        labels = (measurement.labels(model) if measurement.ideal else measurement.labels())
        nz = len(labels)
        B = np.asarray(sys.B, float)
        D = np.asarray(sys.D, float)
        names = list(getattr(sys, "input_labels", []))
        Bw = None
        if B.shape[1] == nz + 1:
            if names and names[-1] != "tau":
                raise DesignError(f"the controller has {nz + 1} inputs; the last must be "
                                  "'tau' (the commanded torque)")
            if np.any(D[:, -1] != 0):
                raise DesignError("the controller's torque input must not feed through "
                                  "(D[:, tau] = 0): the torque depends on it")
            Bw, B, D = B[:, -1], B[:, :-1], D[:, :-1]
        elif B.shape[1] != nz:
            raise DesignError(f"the controller has {B.shape[1]} inputs; the measurement "
                              f"{labels} has {nz} (plus an optional 'tau')")
        if names and not all(n.startswith("u[") for n in names[:nz]) \
                and names[:nz] != labels:
            raise DesignError(f"the controller's inputs {names[:nz]} are not the "
                              f"measurement channels {labels}")
        return cls(model, sys.A, B, sys.C, D, float(dt), measurement, Bw, feedforward,
                   torque_limit, law, name)

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "_xc"):
            self._xc[:] = 0.0
            self._gs[:] = 0.0
            self._st[:] = 0.0
            ck.friction_reset(self._gpar, self._st)
            ck.payload_reset(self._gpar, self._st)
            if self.law is not None:
                self.law.reset()
                self._cs[:] = self.law._cs

    def blocks(self):
        return (self.A, self.B, self.Bw, self.C, self.D, self._xc, self._tff, self._zref,
                self._xref, 0.0 if self.torque_limit is None else self.torque_limit,
                self._gate, self._gpar, self._Pz, self._gs, self._st)

    def settings(self) -> dict:
        d = {"type": self.name, "states": int(self.A.shape[0]),
             "measurement": (self.measurement.labels() if not self.measurement.ideal
                             else "ideal full state"),
             "torque_limit": self.torque_limit, "sample_time": self.sample_time,
             "feedforward": self.feedforward.note or ("none" if not self._tff.size else
                                                      "table")}
        if self.law is not None:
            d["law"] = self.law.settings()
        return d
