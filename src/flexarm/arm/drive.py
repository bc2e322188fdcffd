r"""The harmonic drive's torque-twist law: the catalogue's three-segment stiffness, lost
motion and the kinematic transmission error (issue 22).  The default is the ideal linear
spring of :class:`~flexarm.arm.ArmParameters` (``gear_stiffness``), and every existing
figure stays.

All quantities are on the joint (output) side.  The twist the spring carries is

.. math::

    \delta = \theta_M / N + e(\theta_M) - \theta_J, \qquad
    e(\theta_M) = A_{te}\sin 2\theta_M ,

:math:`e` the kinematic transmission error, periodic at twice the wave-generator angle
(the wave generator turns with the motor; two teeth engage per turn).  The gear torque
on the hub is :math:`T(\delta) + c_J\dot\delta` and, by virtual work, the motor feels it
times :math:`\partial\delta/\partial\theta_M = 1/N + e'(\theta_M)`.

**Three-segment stiffness** (``stiffness_curve = "three_segment"``): the catalogue gives
the twist of a torque (Harmonic Drive, CHA series manual 1018854 12/2015, eqs. 68.1-68.4),

.. math::

    \varphi(T) = T/K_1 \ (T \le T_1), \quad T_1/K_1 + (T - T_1)/K_2 \ (T_1 < T \le T_2),
    \quad T_1/K_1 + (T_2 - T_1)/K_2 + (T - T_2)/K_3 ,

odd in T, hardening (:math:`K_1 \le K_2 \le K_3`); :math:`T(\delta)` is its inverse.
Defaults for a size-17 gear of ratio above 50 (:meth:`Drive.size_17`, the same manual,
table 50.4): :math:`T_1 = 3.9`, :math:`T_2 = 12` N m, :math:`K_1, K_2, K_3 = 10, 14, 16
\times 10^3` N m/rad; the paper's linear :math:`K = 7.5\times 10^3` N m/rad sits below
:math:`K_1`.

**Lost motion** (``lost_motion``, arcmin, the full width w at the joint, the manual's
< 1 arcmin for that size): a soft zone around zero torque.  Its contact law is smooth
(C^1), so that a fixed-step integrator does not chatter at the contact: the twist the
curve sees is :math:`s(\delta) = \delta|\delta|/(2a)` inside :math:`|\delta| \le a = w/2`
and :math:`\delta - \mathrm{sign}(\delta)\,a/2` beyond; its stiffness grows from 0 to the
curve's over the zone, and the lost motion is a/2 of twist at any torque beyond it.
The zone must lie inside the first segment, :math:`a/2 \le T_1/K_1` (the catalogue's
sizes have w <= 1 arcmin, a/2 <= 0.25 arcmin, against T1/K1 = 1.3 arcmin for size 17).

The potential energy :math:`V(\delta) = \int_0^\delta T` is exact (:meth:`Drive.potential`):
the undamped plant conserves T + V (``tests/test_drive.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, nonnegative
from .friction import LuGre, max_tangent

#: the drive's memory in the compiled kernel: the three bristles, their velocities at the
#: substep's start, and the stage's time offset (flexarm.arm.kernel.SP_MEM)
MEMORY_SLOTS = 7

__all__ = ["Drive", "STIFFNESS_CURVES", "ARCMIN"]

STIFFNESS_CURVES = ("linear", "three_segment")
#: rad per arc minute
ARCMIN = math.pi / (180.0 * 60.0)
#: the most lost motion or transmission error a drive may have (arcmin): 1 degree
MAX_ARCMIN = 60.0
#: the numeric settings, all >= 0; the ruled ones may be None (their rule then applies)
_NUMBERS = ("K1", "K2", "K3", "T1", "T2", "lost_motion", "transmission_error",
            "coulomb_friction", "static_friction", "stribeck_velocity", "viscous_friction",
            "bristle_stiffness", "bristle_damping", "joint_coulomb_friction",
            "joint_static_friction", "joint_stribeck_velocity", "joint_viscous_friction",
            "joint_bristle_stiffness", "hysteresis_loss", "hysteresis_stiffness")
_RULED = ("bristle_stiffness", "bristle_damping", "joint_bristle_stiffness",
          "hysteresis_stiffness")
#: the pre-sliding deflection at breakaway that sets a bristle's default stiffness,
#: sigma_0 = F_s / PRESLIDING (rad at the motor shaft; at the output, divided by N)
PRESLIDING = 1e-3


@dataclass(frozen=True)
class Drive:
    """The harmonic drive's torque-twist law (module docstring).

    Parameters
    ----------
    stiffness_curve : str
        ``"linear"`` (the arm's ``gear_stiffness``) or ``"three_segment"``.
    K1, K2, K3 : float
        The three-segment stiffnesses, N m/rad (joint side), K1 <= K2 <= K3.
    T1, T2 : float
        Their limit torques, N m, 0 < T1 < T2.
    lost_motion : float
        The soft zone's full width at the joint, arcmin (0 to 60).
    transmission_error : float
        The amplitude of the kinematic error at twice the wave-generator angle, arcmin
        at the joint (0 to 60).
    coulomb_friction, static_friction, stribeck_velocity, viscous_friction : float
        The motor side's LuGre friction (:mod:`flexarm.arm.friction`): N m, N m (>= the
        Coulomb level; default equal to it), rad/s, N m s/rad.
    static_ratio : float, optional
        The breakaway as a ratio to the Coulomb level (>= 1), instead of
        ``static_friction``: a sweep over the Coulomb level keeps the ratio.
    bristle_stiffness, bristle_damping : float, optional
        sigma_0 (N m/rad) and sigma_1 (N m s/rad); default by rule
        (:meth:`friction_elements`).
    joint_coulomb_friction, joint_static_friction, joint_stribeck_velocity,
    joint_viscous_friction, joint_bristle_stiffness : float
        The output bearing's friction, likewise (torques in N m at the joint).
    hysteresis_loss : float
        The flexspline's torsional hysteresis loss, arcmin (the loop's width at zero
        torque, 0 to 60); ``hysteresis_stiffness`` its element's stiffness (default K1).
    """

    stiffness_curve: str = "linear"
    K1: float = 0.0
    K2: float = 0.0
    K3: float = 0.0
    T1: float = 0.0
    T2: float = 0.0
    lost_motion: float = 0.0
    transmission_error: float = 0.0
    coulomb_friction: float = 0.0
    static_friction: float | None = None
    static_ratio: float | None = None
    stribeck_velocity: float = 1.0
    viscous_friction: float = 0.0
    bristle_stiffness: float | None = None
    bristle_damping: float | None = None
    joint_coulomb_friction: float = 0.0
    joint_static_friction: float | None = None
    joint_stribeck_velocity: float = 1.0
    joint_viscous_friction: float = 0.0
    joint_bristle_stiffness: float | None = None
    hysteresis_loss: float = 0.0
    hysteresis_stiffness: float | None = None

    def __post_init__(self):
        if self.stiffness_curve not in STIFFNESS_CURVES:
            raise ConfigError(f"drive.stiffness_curve = {self.stiffness_curve!r} is not "
                              "allowed; choose " + " or ".join(STIFFNESS_CURVES))
        ratio = self.static_ratio
        if ratio is not None:
            if self.static_friction is not None:
                raise ConfigError("drive.static_friction and drive.static_ratio are both "
                                  "given: give one (the breakaway torque, or its ratio to "
                                  "the Coulomb level)")
            if isinstance(ratio, bool) or not isinstance(ratio, int | float) \
                    or not (math.isfinite(ratio) and ratio >= 1):
                raise ConfigError(f"drive.static_ratio = {ratio!r} is out of range: must be "
                                  ">= 1 (the breakaway over the Coulomb level)")
            # resolved to the torque, so that the settings written back are one of the two
            object.__setattr__(self, "static_friction", ratio * self.coulomb_friction
                               if isinstance(self.coulomb_friction, int | float) else None)
            object.__setattr__(self, "static_ratio", None)
        for key in ("static_friction", "joint_static_friction"):
            if getattr(self, key) is None:      # no stiction beyond the Coulomb level
                object.__setattr__(self, key, getattr(self, key.replace("static", "coulomb")))
        for key in _NUMBERS:
            v = getattr(self, key)
            if v is None and key in _RULED:
                continue
            object.__setattr__(self, key, nonnegative(f"drive.{key}", v))
        for side in ("", "joint_"):
            fc = getattr(self, side + "coulomb_friction")
            fs = getattr(self, side + "static_friction")
            if fs < fc:
                raise ConfigError(f"drive.{side}static_friction = {fs:g} is out of range: the "
                                  f"breakaway torque must be >= drive.{side}coulomb_friction = "
                                  f"{fc:g} (N m)")
            if not getattr(self, side + "stribeck_velocity") > 0:
                raise ConfigError(f"drive.{side}stribeck_velocity = "
                                  f"{getattr(self, side + 'stribeck_velocity'):g} is out of "
                                  "range: must be > 0 (rad/s)")
            if fs > 0 and not fc > 0:
                raise ConfigError(f"drive.{side}coulomb_friction = {fc:g} is out of range: "
                                  f"must be > 0 with drive.{side}static_friction = {fs:g} "
                                  "(the level a sliding bristle settles to)")
        for key in ("bristle_stiffness", "joint_bristle_stiffness", "hysteresis_stiffness"):
            if getattr(self, key) is not None and not getattr(self, key) > 0:
                raise ConfigError(f"drive.{key} = {getattr(self, key):g} is out of range: "
                                  "must be > 0 (N m/rad), or left out for its rule")
        for key in ("lost_motion", "transmission_error", "hysteresis_loss"):
            if getattr(self, key) > MAX_ARCMIN:
                raise ConfigError(f"drive.{key} = {getattr(self, key):g} is out of range: "
                                  f"must be <= {MAX_ARCMIN:g} arcmin (1 degree)")
        if self.stiffness_curve == "three_segment":
            if not 0 < self.K1 <= self.K2 <= self.K3:
                raise ConfigError(f"drive.K1, K2, K3 = {self.K1:g}, {self.K2:g}, {self.K3:g} "
                                  "are out of order: a harmonic drive hardens, 0 < K1 <= K2 "
                                  "<= K3 (N m/rad)")
            if not 0 < self.T1 < self.T2:
                raise ConfigError(f"drive.T1, T2 = {self.T1:g}, {self.T2:g} are out of "
                                  "order: must be 0 < T1 < T2 (N m)")
            a = 0.5 * self.lost_motion * ARCMIN
            if 0.5 * a > self.T1 / self.K1:
                raise ConfigError(
                    f"drive.lost_motion = {self.lost_motion:g} is out of range: its soft "
                    f"zone must lie in the first segment, <= "
                    f"{4 * self.T1 / self.K1 / ARCMIN:.3g} arcmin for T1 / K1")

    @classmethod
    def size_17(cls, **changes) -> Drive:
        """A size-17 harmonic drive of ratio above 50 (docs/model.md, "The harmonic
        drive", has the sources):

        * the CHA series manual 1018854, table 50.4: T1 = 3.9, T2 = 12 N m; K1, K2, K3 =
          10, 14, 16 x 10^3 N m/rad;
        * its section 3.3.4: lost motion < 1 arcmin (taken as 1), hysteresis loss
          < 1 arcmin (taken as 1), transmission accuracy < 1 arcmin peak to peak (an
          amplitude of 0.5);
        * the starting torque of a CSF-17-100, 3.4 N cm at the input, as the motor side's
          breakaway torque; the Coulomb level 2/3 of it and a Stribeck velocity of
          1 rad/s (assumed: the catalogues give curves, not these parameters).
        """
        base = dict(stiffness_curve="three_segment", K1=1.0e4, K2=1.4e4, K3=1.6e4, T1=3.9,
                    T2=12.0, lost_motion=1.0, transmission_error=0.5, hysteresis_loss=1.0,
                    coulomb_friction=0.034 / 1.5, static_ratio=1.5, stribeck_velocity=1.0)
        if "static_friction" in changes:      # the breakaway given as a torque instead
            base.pop("static_ratio")
        base.update(changes)
        return cls(**base)

    @property
    def ideal(self) -> bool:
        """Whether this is the linear spring of the arm's parameters, nothing more."""
        return (self.stiffness_curve == "linear" and self.lost_motion == 0.0
                and self.transmission_error == 0.0 and not self.has_memory)

    @property
    def has_memory(self) -> bool:
        """Whether the drive has friction or hysteresis (internal states)."""
        return (self.static_friction > 0 or self.viscous_friction > 0
                or self.joint_static_friction > 0 or self.joint_viscous_friction > 0
                or self.hysteresis_loss > 0)

    def friction_elements(self, params):
        """The three LuGre elements (:mod:`flexarm.arm.friction`) on the arm ``params``:
        the motor side, the output bearing and the flexspline's hysteresis (a Dahl
        element: F_c = F_s, no micro-damping), their rules applied:

        * bristle stiffness sigma_0 = F_s / PRESLIDING at the motor (1 mrad of
          pre-sliding at breakaway), F_s N / PRESLIDING at the output (the same
          deflection seen through the gear);
        * micro-damping sigma_1 = sqrt(sigma_0 J) (J_M at the motor, J_J at the output):
          the bristle on its shaft's own inertia at a damping ratio of 1/2, the choice of
          the model's authors;
        * hysteresis: a loop of width ``hysteresis_loss`` at zero torque, the
          catalogue's definition, from a saturated element of torque
          T_h = K_1 loss / 2; its stiffness K_1 unless ``hysteresis_stiffness``.
        """
        N = params.gear_ratio
        s0 = (self.bristle_stiffness if self.bristle_stiffness is not None
              else self.static_friction / PRESLIDING)
        s1 = (self.bristle_damping if self.bristle_damping is not None
              else math.sqrt(s0 * params.motor_inertia))
        motor = LuGre(self.coulomb_friction, self.static_friction, self.stribeck_velocity,
                      self.viscous_friction, s0, s1)
        s0j = (self.joint_bristle_stiffness if self.joint_bristle_stiffness is not None
               else self.joint_static_friction * N / PRESLIDING)
        joint = LuGre(self.joint_coulomb_friction, self.joint_static_friction,
                      self.joint_stribeck_velocity, self.joint_viscous_friction, s0j,
                      math.sqrt(s0j * params.joint_inertia))
        K1 = self.segments(params.gear_stiffness)[0]
        Th = 0.5 * K1 * self.hysteresis_loss * ARCMIN
        sh = self.hysteresis_stiffness if self.hysteresis_stiffness is not None else K1
        hyst = LuGre(Th, Th, 1.0, 0.0, sh if Th > 0 else 0.0, 0.0)
        return motor, joint, hyst

    def explicit_rate(self, params) -> float:
        """The largest rate, 1/s, that the drive leaves in ETD4's explicit remainder: the
        micro-damping over its shaft's inertia, sigma_1 / J."""
        motor, joint, _ = self.friction_elements(params)
        return max(motor.damping / params.motor_inertia if motor.has_bristle else 0.0,
                   joint.damping / params.joint_inertia if joint.has_bristle else 0.0)

    def bristle_frequency(self, params) -> float:
        """sqrt(k / J), rad/s, k the largest tangent sigma_0 (1 + F_s / F_c) of a bristle
        (just after a reversal): the fastest bristle on its shaft; RK4's step rule
        counts it."""
        motor, joint, _ = self.friction_elements(params)
        return max(math.sqrt(max_tangent(motor) / params.motor_inertia),
                   math.sqrt(max_tangent(joint) / params.joint_inertia))

    def hysteresis_frequency(self, params) -> float:
        """sqrt(2 sigma_h / (J_M N^2)), rad/s: the flexspline's hysteresis element on its
        stiff branch (just after a reversal its tangent is twice its stiffness) against
        the motor's inertia seen at the joint; 0 without hysteresis.  ETD4's substep rule
        counts it (:class:`flexarm.sim.integrator.ETD4`)."""
        _, _, hyst = self.friction_elements(params)
        if not hyst.has_bristle:
            return 0.0
        return math.sqrt(max_tangent(hyst) / (params.motor_inertia * params.gear_ratio**2))

    def segments(self, gear_stiffness: float):
        """(K1, K2, K3, T1, T2) of the curve; the linear spring as three equal segments."""
        if self.stiffness_curve == "linear":
            K = float(gear_stiffness)
            return K, K, K, math.inf, math.inf
        return self.K1, self.K2, self.K3, self.T1, self.T2

    def _curve(self, s, gear_stiffness):
        """(T, V) of the stiffness curve at the twist s >= 0 (arrays)."""
        K1, K2, K3, T1, T2 = self.segments(gear_stiffness)
        s = np.asarray(s, float)
        if not math.isfinite(T1):            # the linear spring
            return K1 * s, 0.5 * K1 * s * s
        p1 = T1 / K1
        p2 = p1 + (T2 - T1) / K2
        T = np.where(s <= p1, K1 * s,
                     np.where(s <= p2, T1 + K2 * (s - p1), T2 + K3 * (s - p2)))
        d1 = np.minimum(s, p1)
        d2 = np.clip(s - p1, 0.0, p2 - p1)
        d3 = np.maximum(s - p2, 0.0)
        return T, 0.5 * K1 * d1**2 + T1 * d2 + 0.5 * K2 * d2**2 + T2 * d3 + 0.5 * K3 * d3**2

    def torque(self, delta, gear_stiffness: float):
        """T(delta), N m: the spring torque at the twist delta (rad, joint side)."""
        d = np.asarray(delta, float)
        a = 0.5 * self.lost_motion * ARCMIN
        u = np.abs(d)
        s = np.where(u <= a, u * u / (2 * a), u - 0.5 * a) if a > 0 else u
        return np.sign(d) * self._curve(s, gear_stiffness)[0]

    def twist(self, torque, gear_stiffness: float):
        """delta(T), rad: the twist that carries the spring torque T (N m), the inverse of
        :meth:`torque`: the catalogue's phi(T) (module docstring), then the soft zone's
        inverse, sqrt(2 a phi) inside it and phi + a/2 beyond."""
        T = np.asarray(torque, float)
        K1, K2, K3, T1, T2 = self.segments(gear_stiffness)
        u = np.abs(T)
        if math.isfinite(T1):
            p1 = T1 / K1
            p2 = p1 + (T2 - T1) / K2
            s = np.where(u <= T1, u / K1,
                         np.where(u <= T2, p1 + (u - T1) / K2, p2 + (u - T2) / K3))
        else:
            s = u / K1
        a = 0.5 * self.lost_motion * ARCMIN
        if a > 0:
            s = np.where(s <= 0.5 * a, np.sqrt(2.0 * a * s), s + 0.5 * a)
        return np.sign(T) * s

    @property
    def nominal_curve(self) -> tuple | None:
        """(K1, K2, K3, T1, T2) of a three-segment curve, None for the linear spring: what
        a rig design is told of the drive (``RigRules.stiffness_curve``)."""
        if self.stiffness_curve == "linear":
            return None
        return (self.K1, self.K2, self.K3, self.T1, self.T2)

    def curve_only(self) -> Drive:
        """The drive's stiffness curve alone (friction, hysteresis, lost motion and the
        transmission error off): what a feedforward told the nominal curve inverts."""
        return Drive(stiffness_curve=self.stiffness_curve, K1=self.K1, K2=self.K2,
                     K3=self.K3, T1=self.T1, T2=self.T2)

    def potential(self, delta, gear_stiffness: float):
        """V(delta) = int_0^delta T, J (exact: the zone lies in the first segment)."""
        u = np.abs(np.asarray(delta, float))
        a = 0.5 * self.lost_motion * ARCMIN
        if a == 0.0:
            return self._curve(u, gear_stiffness)[1]
        K1 = self.segments(gear_stiffness)[0]
        inside = K1 * np.minimum(u, a) ** 3 / (6 * a)
        s = np.maximum(u - 0.5 * a, 0.5 * a)
        outside = self._curve(s, gear_stiffness)[1] - self._curve(0.5 * a, gear_stiffness)[1]
        return np.where(u <= a, inside, K1 * a * a / 6 + outside)

    def error(self, theta_M):
        """(e, de/dtheta_M) of the transmission error at the motor angle (rad)."""
        A = self.transmission_error * ARCMIN
        th = np.asarray(theta_M, float)
        return A * np.sin(2 * th), 2 * A * np.cos(2 * th)

    def kernel(self, params) -> np.ndarray:
        """The compiled drive's slots ``sp[SP_DRIVE:SP_SIZE]`` on the arm ``params``: the
        law (on, K1, K2, K3, T1, T2, a, A_te), the linear spring's segments equal and its
        limits infinite (:func:`flexarm.arm.kernel.drive_law`); the memory flag and the
        three friction elements (motor, output, hysteresis; :mod:`flexarm.arm.friction`);
        the memory itself, zero (the bristles relaxed)."""
        K1, K2, K3, T1, T2 = self.segments(params.gear_stiffness)
        law = [0.0 if self.ideal else 1.0, K1, K2, K3, T1, T2,
               0.5 * self.lost_motion * ARCMIN, self.transmission_error * ARCMIN]
        elements = [e.kernel() for e in self.friction_elements(params)]
        memory = np.zeros(MEMORY_SLOTS)
        return np.concatenate([law, [1.0 if self.has_memory else 0.0], *elements, memory])

    @classmethod
    def from_settings(cls, table: dict | None) -> Drive:
        """From a scenario's ``[drive]`` table (``drive = "size_17"`` for the defaults)."""
        if not table:
            return cls()
        table = dict(table)
        preset = table.pop("preset", None)
        if preset is not None and preset != "size_17":
            raise ConfigError(f"drive.preset = {preset!r} is not known; choose size_17")
        known = {f for f in cls.__dataclass_fields__}
        for k in table:
            if k not in known:
                raise ConfigError(f"drive.{k} is not a drive setting; known: preset, "
                                  + ", ".join(sorted(known)))
        return cls.size_17(**table) if preset else cls(**table)
