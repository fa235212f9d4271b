"""Errors a user can act on.

`InputError` is raised for a bad scenario, parameter file or URDF. Its message is one line that names the
field and the allowed values; the CLI prints it and exits with status 2 (never a traceback).
"""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message ('' when it has none)."""
    text = str(exc)
    return text.splitlines()[0] if text.strip() else ""


def describe(exc: BaseException) -> str:
    """An exception in one line, 'Type: first line of its message' (what a user's code raised, a fault)."""
    return f"{type(exc).__name__}: {first_line(exc)}"


class InputError(ValueError):
    """A scenario, parameter file or model that cannot be run as given (one-line message)."""

    def __init__(self, where: str, message: str):
        self.where = where
        self.message = message
        super().__init__(f"{where}: {message}" if where else message)


class HardStop(BaseException):
    """Raised by boomsim's own signal handlers inside a user's controller code that has not returned (a
    second Ctrl-C, a run past its wall-time limit): the run ends with `status` and its files are written.
    A BaseException, so that the controller boundary's catch-all tells it from the controller's own."""

    def __init__(self, status: str, message: str):
        self.status = status
        self.message = message
        super().__init__(message)


class ControllerExit(BaseException):
    """`os._exit(code)` called by a user's controller while boomsim holds it (it would end the process
    with no message and no files): a failed run instead."""

    def __init__(self, code):
        self.code = code
        super().__init__(f"os._exit({code!r})")
