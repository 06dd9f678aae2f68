"""The errors a user can cause, apart from everything else so that importing them costs nothing
(the command line needs them before it knows which command runs)."""


class TracksynthError(ValueError):
    """Base of the errors a user can cause and fix (bad values, unreadable inputs); the CLI prints
    them as one line and exits with code 2."""


class ScenarioError(TracksynthError):
    """A scenario value is missing, of the wrong type or out of range."""
