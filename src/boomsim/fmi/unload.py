"""pythonfmu's (and pythonfmu3's) FMU binaries corrupt the host's heap at exit; `finalize_at_exit` prevents it.

The binary keeps its Python state in a static `std::shared_ptr` and resets it again from an
`__attribute__((destructor))` function, `finalizePythonInterpreter`. The binary has STB_GNU_UNIQUE symbols,
so dlclose never unloads it and both run at exit: the shared pointer's static destructor first (one of
exit's handlers), then the destructor function (from _dl_fini), which decrements the count in the control
block the first had freed (valgrind: "invalid read of size 4 ... inside a block of size 128 free'd", in
every run). Where that freed chunk sits in the C library's unsorted bin, the decrement lands on its list
pointer and the next free aborts the process: "corrupted double-linked list", in 1-3 of 100 FMPy hosts.

Calling `finalizePythonInterpreter` while Python is still up (an `atexit` handler) resets the pointer
before either runs: the static destructor and the second reset then find it empty. The function only
releases the state (a host that started Python itself is not finalized by it), and a later instance
makes a new one.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys
from pathlib import Path

_registered: set[str] = set()

#: pythonfmu's exported function that releases its Python state (both pythonfmu 0.7 and pythonfmu3 0.3)
SYMBOL = "finalizePythonInterpreter"


def finalize_at_exit(library: str | Path) -> bool:
    """Have the loaded pythonfmu binary `library` release its Python state at interpreter exit (module doc);
    True if it is loaded here and is pythonfmu's. Linux only (Windows unloads through DllMain)."""
    path = str(library)
    if not sys.platform.startswith("linux") or path in _registered:
        return path in _registered
    try:
        lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_NOW)     # only if it is loaded already
        release = getattr(lib, SYMBOL)
    except (OSError, AttributeError):
        return False
    release.restype, release.argtypes = None, []
    atexit.register(release)
    _registered.add(path)
    return True


def finalize_fmu_binaries_at_exit(fmu_root: str | Path) -> list[str]:
    """`finalize_at_exit` for each loaded pythonfmu binary of an extracted FMU (its `binaries/*/` files);
    returns those registered."""
    root = Path(fmu_root) / "binaries"
    return [str(p) for p in sorted(root.glob("*/*.so")) if finalize_at_exit(p)]
