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

from ..errors import ConfigError

__all__ = ["Drive", "STIFFNESS_CURVES", "ARCMIN"]

STIFFNESS_CURVES = ("linear", "three_segment")
#: rad per arc minute
ARCMIN = math.pi / (180.0 * 60.0)
#: the most lost motion or transmission error a drive may have (arcmin): 1 degree
MAX_ARCMIN = 60.0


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
    """

    stiffness_curve: str = "linear"
    K1: float = 0.0
    K2: float = 0.0
    K3: float = 0.0
    T1: float = 0.0
    T2: float = 0.0
    lost_motion: float = 0.0
    transmission_error: float = 0.0

    def __post_init__(self):
        if self.stiffness_curve not in STIFFNESS_CURVES:
            raise ConfigError(f"drive.stiffness_curve = {self.stiffness_curve!r} is not "
                              "allowed; choose " + " or ".join(STIFFNESS_CURVES))
        for key in ("K1", "K2", "K3", "T1", "T2", "lost_motion", "transmission_error"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or v < 0:
                raise ConfigError(f"drive.{key} = {v!r} is out of range: must be a finite "
                                  "number >= 0")
            object.__setattr__(self, key, float(v))
        for key in ("lost_motion", "transmission_error"):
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
        """A size-17 harmonic drive of ratio above 50: the CHA series manual's table 50.4
        (T1 = 3.9, T2 = 12 N m; K1, K2, K3 = 10, 14, 16 x 10^3 N m/rad) and its lost
        motion (< 1 arcmin, taken as 1) and transmission accuracy (< 1 arcmin peak to
        peak, an amplitude of 0.5)."""
        base = dict(stiffness_curve="three_segment", K1=1.0e4, K2=1.4e4, K3=1.6e4, T1=3.9,
                    T2=12.0, lost_motion=1.0, transmission_error=0.5)
        base.update(changes)
        return cls(**base)

    @property
    def ideal(self) -> bool:
        """Whether this is the linear spring of the arm's parameters, nothing more."""
        return (self.stiffness_curve == "linear" and self.lost_motion == 0.0
                and self.transmission_error == 0.0)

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

    def kernel(self, gear_stiffness: float) -> np.ndarray:
        """The compiled law's parameters: (on, K1, K2, K3, T1, T2, a, A_te) with the
        linear spring's segments equal and its limits infinite
        (:func:`flexarm.arm.kernel.drive_torque`)."""
        K1, K2, K3, T1, T2 = self.segments(gear_stiffness)
        return np.array([0.0 if self.ideal else 1.0, K1, K2, K3, T1, T2,
                         0.5 * self.lost_motion * ARCMIN, self.transmission_error * ARCMIN])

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
