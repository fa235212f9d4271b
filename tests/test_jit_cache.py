"""numba's cache follows every source file a kernel compiles from (`boomsim.jit_cache`)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from boomsim import jit_cache

from conftest import ROOT

PROBE = """
import os
from boomsim.hydraulics.valve import CartridgeValve, cartridge_flow
row = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6).kernel_row(1e-3, 870.0, 4.6e-5, 100.0)
print(repr(cartridge_flow(row, 0.5, 1e6)[0]), os.environ["NUMBA_CACHE_DIR"])
"""


def _copy_packages(dest: Path) -> Path:
    for name, src in (("boomsim", ROOT / "src" / "boomsim"), ("controllers", ROOT / "controllers")):
        shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def _probe(pkg: Path, cache: Path) -> tuple[float, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("BOOMSIM_NUMBA_CACHE_DIR",)}
    env.update(PYTHONPATH=str(pkg), NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    value, folder = out.stdout.split()
    return float(value), folder


@pytest.mark.slow
def test_editing_an_inlined_module_recompiles_the_kernels_that_inline_it(tmp_path):
    """`cartridge_flow` (valve.py) inlines `orifice_flow` (orifice.py). numba alone keys the cached
    `cartridge_flow` on valve.py only, so after an edit of orifice.py it would load the old machine code;
    with the cache keyed on every source, the edited law is what runs."""
    pkg = _copy_packages(tmp_path / "pkg")
    cache = tmp_path / "cache"
    before, folder = _probe(pkg, cache)
    again, folder_again = _probe(pkg, cache)
    assert again == before and folder_again == folder                     # unchanged sources: the same cache
    assert any(Path(folder).rglob("*.nbi"))                               # ... which was written
    orifice = pkg / "boomsim" / "hydraulics" / "orifice.py"
    text = orifice.read_text()
    assert text.count("    q = kx * dp / r4\n") == 1
    orifice.write_text(text.replace("    q = kx * dp / r4\n", "    q = 2.0 * kx * dp / r4\n"))
    after, folder_after = _probe(pkg, cache)
    assert after == 2.0 * before and folder_after != folder
    assert Path(folder_after).parent == cache                            # NUMBA_CACHE_DIR stays the base


def test_the_digest_covers_every_python_source_and_only_those(tmp_path):
    pkg = _copy_packages(tmp_path / "pkg")
    dirs = [pkg / "boomsim", pkg / "controllers"]
    d0 = jit_cache.source_digest(dirs)
    (pkg / "boomsim" / "hydraulics" / "KERNEL_LAYOUT.md").write_text("edited")   # not a source
    assert jit_cache.source_digest(dirs) == d0
    kernel = pkg / "controllers" / "filters.py"
    kernel.write_text(kernel.read_text() + "\n# a comment is an edit too\n")
    assert jit_cache.source_digest(dirs) != d0


def test_old_digests_are_pruned_beyond_the_newest_few(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("BOOMSIM_NUMBA_CACHE_DIR", raising=False)
    for k in range(jit_cache.KEEP_DIGESTS + 3):
        old = tmp_path / f"{k:016x}"
        old.mkdir()
        os.utime(old, (1e9 + k, 1e9 + k))
    folder = jit_cache.configure()
    try:
        kept = sorted(p.name for p in tmp_path.iterdir())
        assert folder.name in kept and len(kept) == jit_cache.KEEP_DIGESTS
        assert f"{jit_cache.KEEP_DIGESTS + 2:016x}" in kept and f"{0:016x}" not in kept    # the newest stay
    finally:
        monkeypatch.undo()
        jit_cache.configure()                  # this process's own folder back, for the tests after this one


AHEAD_PROBE = """
from boomsim import jit_cache
from boomsim.cosim import _advance
from controllers.scripted import CONSTANT_KERNEL
started = jit_cache.compile_ahead(CONSTANT_KERNEL.source, _advance)
print(int(started), CONSTANT_KERNEL.cfunc.cache_hits)
"""


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix" or (os.cpu_count() or 1) < 2, reason="compiles ahead on POSIX with two cores")
def test_a_cold_kernel_compiles_in_a_second_process_and_is_loaded_from_the_cache(tmp_path):
    """A cold cache: the kernel is compiled by a child process while this one would compile the loop;
    `Kernel.cfunc` waits for the child and loads its machine code (a cache hit) instead of compiling it
    again. Once cached, no child is started."""
    env = {k: v for k, v in os.environ.items() if k not in ("BOOMSIM_NUMBA_CACHE_DIR", "BOOMSIM_NO_AHEAD")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")

    def probe() -> list[int]:
        out = subprocess.run([sys.executable, "-c", AHEAD_PROBE], env=env, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return [int(x) for x in out.stdout.split()]

    assert probe() == [1, 1]            # a child compiled it; this process loaded it
    assert probe() == [0, 1]            # cached: loaded, no child
    assert list((tmp_path / "cache").glob("*/ahead-*.lock"))


@jit_cache.njit_one("float64(float64[::1], int64)")
def _pick_one(a, k):
    return a[k]


def test_a_one_signature_function_compiles_on_first_use_and_only_its_declared_signature():
    """`njit_one(sig)` compiles nothing when defined; a jitted caller's constant argument (which compiles a
    Literal specialisation of a plain njit function: see the control) gets the declared signature, and a
    call from Python uses that one too."""
    from numba import njit

    @njit
    def pick_plain(a, k):
        return a[k]

    @njit
    def caller(a):
        return _pick_one(a, 2) + pick_plain(a, 2)

    assert _pick_one.signatures == []
    assert caller(np.arange(3.0)) == 4.0
    assert [str(s) for s in _pick_one.signatures] == ["(Array(float64, 1, 'C', False, aligned=True), int64)"]
    assert "Literal" in str(pick_plain.signatures[0])                       # the control
    assert _pick_one(np.arange(3.0), 1) == 1.0 and len(_pick_one.signatures) == 1


def test_importing_the_controllers_and_the_engine_compiles_none_of_their_helpers():
    """The kernels' one-signature helpers compile when a kernel that calls them is compiled, not at import:
    a warm run loads its kernels whole from the cache and never needs them (they cost ~60 ms of its start),
    and a cold run's parent starts the child that compiles the controller kernel without compiling them
    first (they were 7 s of it)."""
    code = ("import boomsim.cosim, controllers\n"
            "from controllers import arc_kernel, fault_monitor, filters, hydraulic_estimator, valve_model\n"
            "from boomsim.hydraulics import network\n"
            "fs = [hydraulic_estimator.step, fault_monitor.step, fault_monitor.watch_encoder, filters.filter2,\n"
            "      valve_model.flow_to_volts, arc_kernel._shut, arc_kernel._monitor, network._assemble]\n"
            "print(sum(len(f.signatures) for f in fs), sum(f.declared is not None for f in fs))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["0", "8"]


WAITER = """
import time, numpy as np, sys
sys.path.insert(0, {tests!r})
from test_jit_cache import _pick_one
print("started", flush=True)
_pick_one(np.arange(3.0), 1)
print(time.time(), flush=True)
"""


@pytest.mark.skipif(os.name != "posix", reason="flock")
def test_a_first_use_waits_while_another_process_compiles_the_function_meanwhile(tmp_path):
    """While a process holds a function's `compile_meanwhile` lock (it compiles it into the shared cache),
    another process's first use of it waits for the lock, then loads what the first wrote."""
    import fcntl
    import time

    env = {k: v for k, v in os.environ.items() if k not in ("BOOMSIM_NUMBA_CACHE_DIR",)}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    folder = subprocess.run([sys.executable, "-c", "import boomsim, os; print(os.environ['NUMBA_CACHE_DIR'])"],
                            env=env, capture_output=True, text=True, check=True).stdout.strip()
    lock = Path(folder) / f"meanwhile-{__name__}._pick_one.lock"
    with open(lock, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        proc = subprocess.Popen([sys.executable, "-c", WAITER.format(tests=str(Path(__file__).parent))], env=env,
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "started"
        time.sleep(1.0)
        released = time.time()
    done = float(proc.stdout.readline())
    assert proc.wait(timeout=120) == 0
    assert done >= released             # it waited for the lock


MEANWHILE = """
import numpy as np, sys
sys.path.insert(0, {tests!r})
from boomsim import jit_cache
from test_jit_cache import _pick_one
if sys.argv[1] == "compile":
    jit_cache.compile_meanwhile([_pick_one, np.sum])      # np.sum: not an njit_one function, left alone
    print(len(_pick_one.signatures), sum(_pick_one.stats.cache_misses.values()))
else:
    _pick_one(np.arange(3.0), 1)
    print(len(_pick_one.signatures), sum(_pick_one.stats.cache_hits.values()))
"""


@pytest.mark.skipif(os.name != "posix", reason="flock")
def test_compile_meanwhile_compiles_the_declared_signature_into_the_cache_for_the_child(tmp_path):
    """What the parent compiles meanwhile (`jit_cache.compile_meanwhile`) is its one declared signature, in the
    shared cache: the child's first use loads it (a cache hit) instead of compiling it."""
    env = {k: v for k, v in os.environ.items() if k not in ("BOOMSIM_NUMBA_CACHE_DIR",)}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    code = MEANWHILE.format(tests=str(Path(__file__).parent))

    def run(what: str) -> list[str]:
        return subprocess.run([sys.executable, "-c", code, what], env=env, capture_output=True, text=True,
                              check=True).stdout.split()

    assert run("compile") == ["1", "1"]         # compiled here: one signature, one cache miss
    assert run("use") == ["1", "1"]             # the other process: loaded, one cache hit
