"""Where numba keeps boomsim's compiled kernels: a folder named by a digest of every source they compile from.

numba's `cache=True` checks only the source file of the function it caches. boomsim's kernels inline or call
functions from other modules (`hydraulic_step` compiles `valve.py`, `cylinder.py`, `orifice.py`, ... into
itself; the co-simulation loop compiles the controllers' kernels' callers), so after an edit to one of those
modules numba would load the old machine code and run the old physics without a word. Keying the whole
cache on a digest of every `.py` file of the `boomsim` and `controllers` packages (and the numba and Python
versions) makes any such edit a new, empty cache: the next run compiles afresh.

The folder is `$NUMBA_CACHE_DIR/<digest>` when the user set NUMBA_CACHE_DIR, else
`$XDG_CACHE_HOME/boomsim/numba/<digest>` (`~/.cache/...`). Older digests' folders beyond the newest
KEEP_DIGESTS are removed. A user's own kernel is cached there too; numba itself notices edits to the file it
is defined in, and this digest edits to boomsim's.

With a cold cache, `compile_ahead` compiles a run's controller kernel in a second process while this one
compiles the loop (below). The kernels' helpers declared with one signature (`njit_one`) compile when a
kernel that calls them does, not at import.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

KEEP_DIGESTS = 4
_MARK = "BOOMSIM_NUMBA_CACHE_DIR"           # the folder configure() chose, so that child processes keep it


def _package_dirs() -> list[Path]:
    here = Path(__file__).resolve().parent
    dirs = [here]
    for candidate in (here.parent / "controllers", here.parent.parent / "controllers"):
        if (candidate / "__init__.py").is_file():
            dirs.append(candidate)
            break
    return dirs


def source_digest(dirs: list[Path] | None = None) -> str:
    """16 hex digits over the path and bytes of every .py file below `dirs` (default: the boomsim and
    controllers packages), the numba version and the Python version."""
    import importlib.util

    h = hashlib.sha256()
    spec = importlib.util.find_spec("numba")        # its version file, without importing numba (0.5 s)
    if spec is not None and spec.origin:
        version_file = Path(spec.origin).with_name("_version.py")
        if version_file.is_file():
            h.update(version_file.read_bytes())
    h.update(sys.version.encode())
    for root in dirs or _package_dirs():
        for path in sorted(root.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            h.update(path.relative_to(root.parent).as_posix().encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:16]


def cache_dir(digest: str | None = None) -> Path:
    """The folder for the current sources (module doc); not created."""
    digest = digest or source_digest()
    chosen = os.environ.get(_MARK)
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and user == chosen:             # set by configure() in a parent process: its base is one up
        user = str(Path(user).parent)
    if user:
        return Path(user) / digest
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "boomsim" / "numba" / digest


def _prune(folder: Path) -> None:
    """Remove the folders of all but the newest KEEP_DIGESTS digests beside `folder` (never `folder`)."""
    try:
        siblings = [p for p in folder.parent.iterdir() if p.is_dir() and p != folder and len(p.name) == 16]
        siblings.sort(key=lambda p: p.stat().st_mtime, reverse=True)
        for old in siblings[KEEP_DIGESTS - 1:]:
            shutil.rmtree(old, ignore_errors=True)
    except OSError:
        pass                                # a cache, not a result: never fail a run over it


def configure() -> Path | None:
    """Point numba's cache at `cache_dir()` before any boomsim kernel is decorated (called from
    `boomsim/__init__`); where that folder cannot be made, a digest folder under the temporary directory.
    Returns the folder, or None when neither can be made."""
    import tempfile

    digest = source_digest()
    for folder in (cache_dir(digest), Path(tempfile.gettempdir()) / f"boomsim-numba-{getattr(os, 'getuid', lambda: 0)()}" / digest):
        try:
            fresh = not folder.is_dir()
            folder.mkdir(parents=True, exist_ok=True)
            os.utime(folder)                # the newest used, for _prune
            break
        except OSError:                     # a read-only home: the temporary folder instead
            continue
    else:
        return None
    if fresh:
        _prune(folder)
    os.environ["NUMBA_CACHE_DIR"] = os.environ[_MARK] = str(folder)
    if "numba" in sys.modules:              # numba read its environment already: tell its config directly
        from numba.core import config
        config.CACHE_DIR = str(folder)
    return folder


# ------------------------------------------------------------------------------ one signature, compiled on use
# `@njit(signature)` compiles (or loads) at import, in every process that imports the module: a cold run's
# parent compiled the controller's helpers at import (7 s) before it could start the child that needs them,
# and a warm run loaded them although the kernel that calls them comes from the cache whole (60 ms).
# `njit_one(signature)` is the same declaration compiled when first needed: by the caller's typing, or a call
# from Python. Either way it compiles exactly that signature and then no other, as @njit(signature) does
# (a caller's constant argument would otherwise compile a specialisation of its own).

_DEFERRED_CLASS = None


def _deferred_class():
    global _DEFERRED_CLASS
    if _DEFERRED_CLASS is None:
        from numba.core import typeinfer
        from numba.core.registry import CPUDispatcher

        class OneSignatureDispatcher(CPUDispatcher):
            declared = None                 # the signature (set per instance; None: a plain dispatcher)

            def compile(self, sig):
                if self.declared is None or not self._can_compile:
                    return super().compile(sig)
                wait_shared(self.py_func)   # another process compiling it: load what it writes
                with typeinfer.register_dispatcher(self):
                    entry = super().compile(self.declared)
                self.disable_compile()
                return entry

        _DEFERRED_CLASS = OneSignatureDispatcher
    return _DEFERRED_CLASS


def njit_one(signature: str):
    """`@njit(signature, cache=True)`, compiled when first used instead of at import (above)."""
    def decorate(func):
        from numba.core import config
        if config.DISABLE_JIT:
            return func
        dispatcher = _deferred_class()(py_func=func, locals={}, targetoptions={"nopython": True})
        dispatcher.declared = signature
        dispatcher.enable_caching()
        return dispatcher
    return decorate


def compile_meanwhile(dispatchers) -> None:
    """In the process that started a child compiling a kernel (`compile_ahead`): compile these of the
    kernel's `njit_one` callees now, each under a lock the child's first use waits on, so that the child
    loads them from the cache instead of compiling them after its own share of the work."""
    if os.name != "posix":
        return
    for d in dispatchers:
        if getattr(d, "declared", None) is None:    # not an njit_one dispatcher (NUMBA_DISABLE_JIT: a function)
            continue
        name = _name(d.py_func)
        lock = _lock_path(name, "meanwhile")
        if lock is None or not d._can_compile:
            continue
        with open(lock, "a") as f:
            if _take(f):                    # else another process compiles it: the first use waits for it
                _HOLDING.add(name)
                try:
                    d.compile(d.declared)
                finally:
                    _HOLDING.discard(name)


_HOLDING: set[str] = set()          # the compile_meanwhile locks this process holds (a flock of its own would wait)


def wait_shared(py_func) -> None:
    """Before compiling `py_func`: wait while another process holds its `compile_meanwhile` lock."""
    name = _name(py_func)
    if name not in _HOLDING:
        _wait_unlocked(_lock_path(name, "meanwhile"))


# ------------------------------------------------------------------------------- compiling in a second process
# A cold first run compiles two large, independent pieces: the co-simulation loop (`cosim._advance`, with the
# hydraulics) and the controller's kernel (a cfunc the loop calls through a pointer). numba compiles in one
# thread, so on a machine with a second core the kernel is compiled by a child process into the same cache
# while this process compiles the loop (first the kernel's `meanwhile` helpers, which the child would
# otherwise compile before its own share: the estimator's and the monitor's steps, 4 s); `Kernel.cfunc` then
# waits for the child's lock and loads the kernel from the cache. The child holds an flock on a file beside
# the cache while it compiles, so that another process (a second test worker, a second sweep worker) waits
# for it rather than compiling the same kernel again.

_AHEAD: dict[str, object] = {}          # "module:qualname" -> the child process compiling it (this process's)


def is_cached(py_func) -> bool:
    """True when numba's cache (the folder `configure()` chose) holds an index for py_func."""
    try:
        from numba.core.caching import FunctionCache
        return os.path.exists(FunctionCache(py_func)._cache_file._index_path)
    except Exception:                   # not cacheable (no source file, a lambda): nothing to load
        return False


def _name(py_func) -> str:
    return f"{py_func.__module__}:{py_func.__qualname__}"


def _lock_path(name: str, kind: str = "ahead") -> Path | None:
    folder = os.environ.get(_MARK)
    return Path(folder) / f"{kind}-{name.replace(':', '.')}.lock" if folder else None


def compile_ahead(kernel_source, busy_with, meanwhile=()) -> bool:
    """Start compiling the controller kernel `kernel_source` (the plain function a `controllers.base.Kernel`
    compiles) in a child process, when that helps: neither it nor `busy_with` (the dispatcher this process
    compiles next) is in the cache, the function is boomsim's own (importable by name in the child), the
    machine has a second core, and no other process is compiling it already. Once started, this process
    compiles `meanwhile` (`compile_meanwhile`) before it goes on. Returns True when a child was started (or
    one of this process's is running)."""
    import importlib.util
    import subprocess

    name = _name(kernel_source)
    if name in _AHEAD:
        return True
    if (os.name != "posix" or (os.cpu_count() or 1) < 2 or os.environ.get("BOOMSIM_NO_AHEAD")
            # an interpreter embedded in another program (an FMU's host) has no python to start
            or not Path(sys.executable or "-").name.lower().startswith("python")
            or kernel_source.__module__.split(".")[0] not in ("boomsim", "controllers")
            or importlib.util.find_spec(kernel_source.__module__) is None
            or is_cached(busy_with.py_func) or is_cached(kernel_source)):
        return False
    lock = _lock_path(name)
    if lock is None or _locked(lock):
        return False
    roots = {str(p.parent) for p in _package_dirs()}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([*sorted(roots), os.environ.get("PYTHONPATH", "")]))
    try:
        proc = subprocess.Popen([sys.executable, "-m", "boomsim.jit_cache", name], env=env,
                                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    except OSError:
        return False
    _AHEAD[name] = proc
    import atexit
    atexit.register(_stop, proc)        # this process ended first (an error, a Ctrl-C): the child is not needed
    compile_meanwhile(meanwhile)
    return True


def _stop(proc) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def _take(f) -> bool:
    """Take the exclusive flock on the open lock file f without waiting; False when another process holds it."""
    import fcntl

    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _locked(lock: Path) -> bool:
    """True when another process holds `lock` (it compiles that kernel now)."""
    try:
        with open(lock, "a") as f:
            return not _take(f)             # closing the file releases it
    except OSError:
        return False


def wait_ahead(kernel_source) -> None:
    """Before compiling `kernel_source`: wait for a process compiling it into the cache (this process's child,
    or another's), so that numba loads it instead of compiling it a second time. A child that failed leaves
    nothing in the cache, and the caller compiles it as it would have."""
    name = _name(kernel_source)
    proc = _AHEAD.pop(name, None)
    if proc is not None:
        # the child says when it holds the lock (or ends without a word): then the lock's release says its
        # kernel is in the cache, a second before the child has shut its interpreter down (measured)
        proc.stdout.readline()
        proc.stdout.close()
    _wait_unlocked(_lock_path(name))


def _wait_unlocked(lock: Path | None) -> None:
    """Block while another process holds the flock on `lock` (nothing to wait for: no such file)."""
    if os.name == "posix" and lock is not None and lock.exists():
        import fcntl
        try:
            with open(lock, "a") as f:
                fcntl.flock(f, fcntl.LOCK_SH)       # blocks while a compiling process holds it
        except OSError:
            pass


def _compile_child(name: str) -> int:
    """The child's work: compile the kernel `name` ("module:qualname") into the cache, holding its lock."""
    import importlib

    module, qualname = name.split(":")
    with open(_lock_path(name), "a") as f:
        taken = _take(f)
        print("locked" if taken else "busy", flush=True)        # to the parent (`wait_ahead`)
        if not taken:
            return 0                    # another process compiles it already: the parent waits on its lock
        func = importlib.import_module(module)
        for part in qualname.split("."):
            func = getattr(func, part)
        from controllers.base import compile_kernel
        compile_kernel(func)
    return 0


if __name__ == "__main__":
    sys.exit(_compile_child(sys.argv[1]))
