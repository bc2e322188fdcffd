"""Errors that flexarm reports to a user as one line, without a traceback."""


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
