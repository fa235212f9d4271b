"""MuJoCo's C step functions, callable from numba-compiled loops.

The co-simulation's inner loop runs compiled (numba) and steps MuJoCo through the C entry points of the
same `libmujoco` that the `mujoco` Python package has loaded, on the raw `MjModel._address` /
`MjData._address` pointers (passed as 64-bit integers; the C calling convention passes both in the same
registers). Per step this saves the Python round trips that otherwise cost more than MuJoCo itself.

The functions are handed to compiled code as first-class function arguments (numba's
WrapperAddressProtocol), not captured as ctypes globals: that keeps the compiled loop cacheable on disk, so a
new process does not pay its compilation again.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numba.experimental.function_type  # noqa: F401  (registers typeof for WrapperAddressProtocol)
from numba import types
from numba.core.typing.typeof import typeof_impl


def _load() -> ctypes.CDLL:
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return ctypes.CDLL(found[0])
    raise RuntimeError(f"libmujoco not found in {folder}: the mujoco wheel layout changed")


_LIB = _load()
_MODEL_DATA_SIG = types.void(types.int64, types.int64)


class CFunction(types.WrapperAddressProtocol):
    """A `void f(const mjModel*, mjData*)` entry point of libmujoco, as a numba first-class function."""

    def __init__(self, name: str):
        self.name = name
        self._address = ctypes.cast(getattr(_LIB, name), ctypes.c_void_p).value

    def __wrapper_address__(self) -> int:
        return self._address

    def signature(self):
        return _MODEL_DATA_SIG


_CFUNCTION_TYPE = types.FunctionType(_MODEL_DATA_SIG)


@typeof_impl.register(CFunction)
def _typeof_cfunction(val, c):
    return _CFUNCTION_TYPE          # made once, not at every call into the compiled loop (numba's default)


mj_step1 = CFunction("mj_step1")
mj_step2 = CFunction("mj_step2")
