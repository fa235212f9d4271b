"""Every shipped scenario loads and runs briefly: no NaN, no MuJoCo warning, no solver failure."""

import numpy as np
import pytest

from boomsim.cosim import Simulation
from boomsim.scenario import load_scenario

from conftest import SCENARIOS

FILES = sorted(SCENARIOS.glob("*.toml"))


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_scenario_runs_clean(path):
    s = load_scenario(path)
    # a second, or past the scenario's last fault event (a fault must start inside the run)
    events = [t for f in s.faults for t in (f.start, f.end) if t is not None]
    short = min(s.run.duration, max([1.0] + [t + 0.3 for t in events]))
    sim = Simulation(load_scenario(path, [f"run.duration={short}"]))
    r = sim.run()
    assert r.summary["status"] == "completed", r.summary.get("message")
    faulty = np.zeros(len(r.signals), dtype=bool)      # where a fault acts (a dead transducer reads NaN)
    for i, name in enumerate(r.columns):
        if name.startswith("fault."):
            faulty |= r.signals[:, i] > 0.0
    for i, name in enumerate(r.columns):
        col = r.signals[:, i]
        if name.startswith("ctrl."):        # a passive joint's telemetry is NaN throughout, by design
            assert np.all(np.isfinite(col[~faulty])) or np.all(np.isnan(col)), name
        else:
            assert np.all(np.isfinite(col)), name
    assert all(w.number == 0 for w in sim.plant.data.warning)
    assert r.summary["guards"]["newton_not_converged_steps"] == 0
    assert r.summary["guards"]["min_volume_steps"] == 0


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_validating_a_table_leaves_it_as_it_was(path):
    """A sweep's runs of one plant sample share their tables but [control]: validation must not change one."""
    import copy

    from boomsim.scenario import read_toml, scenario_from_table

    raw = read_toml(path, "scenario")
    before = copy.deepcopy(raw)
    scenario_from_table(raw, path)
    assert raw == before
