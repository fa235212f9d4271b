"""Errors a user can act on.

`InputError` is raised for a bad scenario, parameter file or URDF. Its message is one line that names the
field and the allowed values; the CLI prints it and exits with status 2 (never a traceback).
"""


class InputError(ValueError):
    """A scenario, parameter file or model that cannot be run as given (one-line message)."""

    def __init__(self, where: str, message: str):
        self.where = where
        self.message = message
        super().__init__(f"{where}: {message}" if where else message)
