import os
import time
from pathlib import Path

import pytest

# as the `boomsim` command does (cli.console_main): the tests' own compiles skip numba's colouring of failed
# typing attempts; set before any test module imports numba
os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(autouse=True, scope="session")
def _rerun_home(tmp_path_factory):
    # rerun-sdk writes analytics/config files under the home folder on first use: keep tests hermetic
    home = tmp_path_factory.mktemp("xdg")
    os.environ["XDG_CONFIG_HOME"] = str(home / "config")
    os.environ["XDG_DATA_HOME"] = str(home / "data")
    yield


def assert_input_error(code: int, capsys, field: str) -> str:
    """The promise for bad input: exit 2 and one line on stderr, no traceback, naming the field."""
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert field in err, err
    return err


#: the arm's cartridges as ideal as the model allows (linear characteristic, no play, no flow forces, no
#: scatter): for tests of a mechanism that the valves' imperfections would only blur
IDEAL_VALVES = ["hydraulics.valves.characteristic=[0.0, 0.2, 0.4, 0.6, 0.8, 1.0]", "hydraulics.valves.hysteresis=0.0",
                "hydraulics.valves.flow_force_pressure=0.0", "hydraulics.scatter.rated_flow=0.0",
                "hydraulics.scatter.deadband=0.0", "hydraulics.scatter.bandwidth=0.0"]
#: ... and without the chambers' port relief and anti-cavitation valves
NO_PORT_VALVES = [f"hydraulics.cylinders.{c}.{f}=0.0" for c in ("swing", "boom", "stick")
                  for f in ("port_relief_pressure", "anticavitation_gain")]


def wait_running(proc, out: Path, timeout: float = 600.0) -> None:
    """Until a `boomsim run` subprocess writing to `out` is past start-up (its progress is not printed with
    --quiet, so: until its folder's lock file exists, then a second more). The timeout covers a cold numba
    cache on a loaded machine (every kernel compiled: a minute or more)."""
    deadline = time.monotonic() + timeout
    while not (out / ".boomsim.lock").exists() and time.monotonic() < deadline:
        if proc.poll() is not None:
            return
        time.sleep(0.02)
    time.sleep(1.0)
