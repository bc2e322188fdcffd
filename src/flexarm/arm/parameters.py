"""Physical parameters of the one-link flexible-joint / flexible-link arm.

The defaults are Table I of Jia et al. with the density typo corrected: the printed
"linear density 2.7e-4 kg/m^3" is read as aluminium, 2700 kg/m^3, so that
rho*A = 0.324 kg/m (see ``docs/paper-notes.md``).  Quantities Table I omits (damping,
tip rotary inertia) default to zero so that the paper is reproduced as written.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from ..errors import ConfigError

__all__ = ["ArmParameters", "TABLE_I"]


@dataclass(frozen=True)
class _Spec:
    unit: str
    low: float
    low_inclusive: bool
    high: float = math.inf
    high_inclusive: bool = False
    doc: str = ""


# Allowed ranges.  A zero beam length, stiffness or motor inertia makes the model
# singular; tip mass and inertia may be zero.  The plausibility bounds of a real
# single-link arm (docs/model.md, "Plausible arms"):
#: m: three times the longest manipulator link flown (SSRMS, 17 m booms)
MAX_LENGTH = 50.0
#: payload over link mass, m_p / (rho A L): beyond it the link is a massless spring to
#: 0.1 % of the moving mass and a lumped model says the same, better conditioned
MAX_MASS_RATIO = 1000.0
#: L / h, the least slenderness of an Euler-Bernoulli beam: shear and rotary inertia
#: (Timoshenko) lower the clamped mode i by about (beta_i L)^2 (h/L)^2 (1 + E/(kappa G))
#: / 24: at L/h = 10, 0.6 % for the first mode and 10 % for the third
MIN_SLENDERNESS = 10.0
_SPECS: dict[str, _Spec] = {
    "length": _Spec("m", 0.0, False, MAX_LENGTH, True, doc="beam length L"),
    "thickness": _Spec("m", 0.0, False, doc="beam thickness h (strain at the surface is h/2 u'')"),
    "width": _Spec("m", 0.0, False, doc="beam width b"),
    "density": _Spec("kg/m^3", 0.0, False, doc="volumetric density of the beam material"),
    "bending_stiffness": _Spec("N m^2", 0.0, False, doc="EI"),
    "tip_mass": _Spec("kg", 0.0, True, doc="payload point mass m_p"),
    "tip_inertia": _Spec("kg m^2", 0.0, True, doc="payload rotary inertia about the tip"),
    "motor_inertia": _Spec("kg m^2", 0.0, False, doc="rotor inertia J_M"),
    "joint_inertia": _Spec("kg m^2", 0.0, True, doc="hub / output-shaft inertia J_J"),
    "gear_stiffness": _Spec("N m/rad", 0.0, False, doc="harmonic-drive torsional stiffness K"),
    "gear_ratio": _Spec("-", 0.0, False, doc="reduction ratio N (motor angle / joint angle)"),
    "joint_damping": _Spec("N m s/rad", 0.0, True,
                           doc="viscous damping of the harmonic drive, parallel to K"),
    "motor_damping": _Spec("N m s/rad", 0.0, True, doc="viscous friction on the motor shaft"),
}
_MODAL_DAMPING = _Spec("-", 0.0, True, 1.0, False, doc="modal damping ratio zeta_i")


def _check_number(key: str, value, spec: _Spec) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key} = {value!r} is not a number; give a value in {spec.unit}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{key} = {value} is not finite; give a finite value in {spec.unit}")
    lo_ok = value >= spec.low if spec.low_inclusive else value > spec.low
    hi_ok = value <= spec.high if spec.high_inclusive else value < spec.high
    if not (lo_ok and hi_ok):
        raise ConfigError(f"{key} = {value:g} is out of range: {_range_text(spec)}")
    return value


def _range_text(spec: _Spec) -> str:
    lo = (">= " if spec.low_inclusive else "> ") + f"{spec.low:g}"
    if math.isinf(spec.high):
        return f"must be {lo} ({spec.unit})"
    hi = ("<= " if spec.high_inclusive else "< ") + f"{spec.high:g}"
    return f"must be {lo} and {hi} ({spec.unit})"


@dataclass(frozen=True)
class ArmParameters:
    """Parameters of the motor + harmonic drive + hub + beam + payload chain (SI units).

    Parameters
    ----------
    length, thickness, width : float
        Beam length L, thickness h and width b in m.
    density : float
        Beam material density in kg/m^3 (so rho*A = density * width * thickness).
    bending_stiffness : float
        Flexural rigidity EI in N m^2.
    tip_mass, tip_inertia : float
        Payload point mass m_p (kg) and its rotary inertia about the tip (kg m^2).
    motor_inertia, joint_inertia : float
        Rotor inertia J_M and hub inertia J_J in kg m^2.
    gear_stiffness, gear_ratio : float
        Harmonic-drive stiffness K (N m/rad, joint side) and ratio N.
    modal_damping : float or tuple of float
        Modal damping ratio, one value for all modes or one per mode.
    joint_damping : float
        Viscous damping c_J of the harmonic drive acting on the deflection rate, N m s/rad.
    motor_damping : float
        Viscous friction c_M on the motor shaft, N m s/rad.
    """

    length: float = 0.7
    thickness: float = 0.004
    width: float = 0.03
    density: float = 2700.0
    bending_stiffness: float = 11.36
    tip_mass: float = 0.2
    tip_inertia: float = 0.0
    motor_inertia: float = 0.106e-4
    joint_inertia: float = 0.42e-4
    gear_stiffness: float = 7.5e3
    gear_ratio: float = 100.0
    modal_damping: float | tuple[float, ...] = 0.0
    joint_damping: float = 0.0
    motor_damping: float = 0.0

    def __post_init__(self):
        for name, spec in _SPECS.items():
            object.__setattr__(self, name, _check_number(f"arm.{name}", getattr(self, name), spec))
        md = self.modal_damping
        if isinstance(md, list | tuple):
            if len(md) == 0:
                raise ConfigError("arm.modal_damping = [] is empty: give a ratio or one per mode")
            md = tuple(_check_number(f"arm.modal_damping[{i}]", v, _MODAL_DAMPING)
                       for i, v in enumerate(md))
        else:
            md = _check_number("arm.modal_damping", md, _MODAL_DAMPING)
        object.__setattr__(self, "modal_damping", md)
        if self.tip_mass > MAX_MASS_RATIO * self.beam_mass:
            raise ConfigError(
                f"arm.tip_mass = {self.tip_mass:g} is out of range: a single-link arm's "
                f"payload is at most {MAX_MASS_RATIO:g} x its link's mass, here "
                f"{MAX_MASS_RATIO * self.beam_mass:.4g} kg (docs/model.md, \"Plausible arms\")")
        if self.length < MIN_SLENDERNESS * self.thickness:
            raise ConfigError(
                f"arm.thickness = {self.thickness:g} is out of range: an Euler-Bernoulli link "
                f"is at most 1/{MIN_SLENDERNESS:g} of its length thick, here "
                f"{self.length / MIN_SLENDERNESS:.4g} m (docs/model.md, \"Plausible arms\")")

    # Derived quantities -------------------------------------------------------------
    @property
    def rho_a(self) -> float:
        """Mass per unit length rho*A in kg/m."""
        return self.density * self.width * self.thickness

    @property
    def beam_mass(self) -> float:
        return self.rho_a * self.length

    @property
    def mass_ratio(self) -> float:
        """alpha = m_p / (rho A L), the payload-to-beam mass ratio of the frequency equation."""
        return self.tip_mass / self.beam_mass

    @property
    def hub_inertia_rigid(self) -> float:
        """I_0 = J_J + rho A L^3/3 + m_p L^2 + J_p: joint-side inertia of the rigid arm."""
        return (self.joint_inertia + self.rho_a * self.length**3 / 3.0
                + self.tip_mass * self.length**2 + self.tip_inertia)

    def damping_ratios(self, n_modes: int) -> tuple[float, ...]:
        """The modal damping ratio of each of ``n_modes`` modes."""
        md = self.modal_damping
        if isinstance(md, tuple):
            if len(md) != n_modes:
                raise ConfigError(
                    f"arm.modal_damping has {len(md)} values but model.n_modes = {n_modes}: "
                    "give one ratio, or exactly one per mode")
            return md
        return (md,) * n_modes

    def replace(self, **changes) -> ArmParameters:
        """A copy with some parameters changed (validated like the original)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            key = sorted(unknown)[0]
            raise ConfigError(f"arm.{key} is not a known arm parameter; known: "
                              + ", ".join(self.keys()))
        data = self.to_dict()
        data.update(changes)
        return ArmParameters(**data)

    def to_dict(self) -> dict:
        d = asdict(self)
        if isinstance(d["modal_damping"], tuple):
            d["modal_damping"] = list(d["modal_damping"])
        return d

    @classmethod
    def keys(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls, table: dict, prefix: str = "arm") -> ArmParameters:
        """Build from a scenario's ``[arm]`` table; missing keys take Table I values."""
        if not isinstance(table, dict):
            raise ConfigError(f"{prefix} must be a table of arm parameters")
        known = cls.keys()
        for key in table:
            if key not in known:
                raise ConfigError(f"{prefix}.{key} is not a known arm parameter; known: "
                                  + ", ".join(known))
        try:
            return cls(**table)
        except ConfigError as exc:
            msg = str(exc)
            if prefix != "arm" and msg.startswith("arm."):
                # the checks name arm.<key>; the table checked may be another
                raise ConfigError(prefix + msg[3:]) from None
            raise

    @staticmethod
    def describe(key: str) -> str:
        spec = _SPECS.get(key, _MODAL_DAMPING if key == "modal_damping" else None)
        return "" if spec is None else f"{spec.doc} [{spec.unit}]"


TABLE_I = ArmParameters()
"""Table I of the paper, density corrected to 2700 kg/m^3."""
