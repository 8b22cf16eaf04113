"""The one exception type for problems a user can cause and fix."""


class CalibrationError(Exception):
    """Bad input or degenerate data; the message says what is wrong and how to fix it.

    The CLI prints the message on one line and exits with status 2.
    """


class UnobservableError(CalibrationError):
    """The data leave part of the unknowns undetermined (singular information)."""
