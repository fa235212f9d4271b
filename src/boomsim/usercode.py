"""Where boomsim calls a user's code (a controller's import, constructor, reset and step)."""

from __future__ import annotations

import os
import threading

from boomsim.errors import ControllerExit


class user_code:
    """Around a user's controller code in the main thread: `episode.in_user_code` is set (boomsim's signal
    handlers raise HardStop only there, never inside the writing of a chunk), and `os._exit` raises
    ControllerExit instead of ending the process with no message and no files."""

    def __init__(self, episode=None):
        self.episode = episode
        self.patched = threading.current_thread() is threading.main_thread()

    def __enter__(self):
        if self.patched:
            os._exit = _refuse_exit
        if self.episode is not None:
            self.episode.in_user_code = True

    def __exit__(self, *exc):
        if self.episode is not None:
            self.episode.in_user_code = False
        if self.patched:
            os._exit = REAL_EXIT


#: os._exit itself (user_code replaces it while a controller runs)
REAL_EXIT = os._exit


def _refuse_exit(code=0):
    raise ControllerExit(code)
