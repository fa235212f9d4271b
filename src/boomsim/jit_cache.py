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
