import os
from pathlib import Path

import pytest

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
