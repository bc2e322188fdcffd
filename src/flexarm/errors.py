"""Errors that flexarm reports to a user as one line, without a traceback."""

import math


class FlexarmError(Exception):
    """Base class of the errors the command line turns into a one-line message."""


class ConfigError(FlexarmError, ValueError):
    """A setting is missing, unknown, of the wrong type or out of its allowed range.

    The message always names the offending setting (as a dotted key such as
    ``arm.tip_mass``) and says what is allowed.
    """


class DesignError(FlexarmError, ValueError):
    """A controller cannot be designed from the given model (e.g. uncontrollable)."""


class SimulationDiverged(FlexarmError, RuntimeError):
    """The closed loop blew up; the message names the time and the state."""

    def __init__(self, message, t=None, state=None):
        super().__init__(message)
        self.t = t
        self.state = state


def nonnegative(key: str, value) -> float:
    """``value`` as a float, or the one-line ConfigError naming ``key`` when it is not a
    finite number >= 0."""
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value < 0:
        raise ConfigError(f"{key} = {value!r} is out of range: must be a finite number >= 0")
    return float(value)
