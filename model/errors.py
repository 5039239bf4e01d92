"""The one exception family of flexarm: every error a user can act on derives from FlexarmError."""


class FlexarmError(Exception):
    """Base class of all errors flexarm raises on purpose."""


class SceneError(FlexarmError, ValueError):
    """A scene (or scene file) is invalid. ``field`` names the dotted key, ``value`` the bad value."""

    def __init__(self, field: str, value, reason: str):
        self.field, self.value, self.reason = field, value, reason
        super().__init__(f"{field} = {value!r}: {reason}")


class InputError(FlexarmError, ValueError):
    """A drive signal or a command-line argument is invalid."""


class SimulationFailed(FlexarmError, RuntimeError):
    """The integrator could not finish (the Trajectory keeps the segments completed before the failure)."""


class InfeasibleSlew(FlexarmError):
    """A slew request cannot meet its limits; ``shortest_time`` is the shortest feasible time found."""

    def __init__(self, message: str, shortest_time: float | None = None):
        self.shortest_time = shortest_time
        super().__init__(message)


class SolverFailed(FlexarmError, RuntimeError):
    """An optimisation solver did not converge; ``status`` and ``iterations`` say how it ended."""

    def __init__(self, message: str, status: str, iterations: int | None = None):
        self.status, self.iterations = status, iterations
        super().__init__(f"{message} (status {status}, {iterations} iterations)")
