"""pv-arc's fault monitor (controllers.fault_monitor) and the reconfiguration around a stuck cartridge
(controllers.arc_kernel._reconfigure): the residuals are the nominal chamber equations' misfit, each
hypothesis's signature is the one its physics gives, fault-free runs stay silent, a stuck valve 2 is found
and the extension finished without it, and a fault with no way round it stops the joint where it is."""

import numpy as np
import pytest

from boomsim.cli import main
from boomsim.cosim import Simulation
from boomsim.scenario import load_scenario
from controllers import fault_monitor as fmon
from controllers import hydraulic_estimator as hest

from conftest import SCENARIOS, assert_input_error

PAPER = SCENARIOS / "paper_boom_50lb.toml"
A1, A2 = 2.027e-3, 1.069e-3
D_HEAD = (-1.0, 1.0, -1.0, 0.0, 0.0)        # each cartridge's port direction into the head (Fig. 1) ...
D_ROD = (0.0, 0.0, 1.0, 1.0, -1.0)          # ... and into the rod


def _estimator_state(flows=(0.0,) * 5, p1_rate=0.0, p2_rate=0.0, xdot=0.0):
    he = np.zeros(hest.HS_SIZE)
    for c, q in enumerate(flows):
        he[hest.HS_F + 2 * c] = q / hest.FLOW_SCALE
    he[hest.HS_P1 + 1], he[hest.HS_P2 + 1], he[hest.HS_V] = p1_rate, p2_rate, xdot / hest.FLOW_SCALE
    return he


def test_the_residuals_are_the_nominal_chamber_equations_misfit():
    """A plant that does what the model says (eq. 2: V1 P1' / beta = Q2 - Q1 - Q3 - A1 xdot, and the rod's)
    leaves nothing; the same pressures with valve 2's modelled flow missing from the plant leave exactly
    minus that flow on the head and nothing on the rod."""
    v1, v2, beta, xdot = 3e-4, 2e-4, 1e9, 0.01
    flows = (0.0, 8e-5, 0.0, 0.0, 1.5e-5)
    p1_rate = beta / v1 * (flows[1] - A1 * xdot)
    p2_rate = beta / v2 * (-flows[4] + A2 * xdot)
    r_h, r_r, q_h, q_r = fmon.residuals(_estimator_state(flows, p1_rate, p2_rate, xdot), beta, 2e6, 5e5,
                                        v1, v2, A1, A2)
    assert abs(r_h) < 1e-12 and abs(r_r) < 1e-12
    assert q_h == pytest.approx((flows[1] + A1 * xdot) / hest.FLOW_SCALE)
    p1_rate_stuck = beta / v1 * (0.0 - A1 * xdot)             # the plant passed nothing through valve 2
    r_h, r_r, _, _ = fmon.residuals(_estimator_state(flows, p1_rate_stuck, p2_rate, xdot), beta, 2e6, 5e5,
                                    v1, v2, A1, A2)
    assert r_h == pytest.approx(-flows[1] / hest.FLOW_SCALE) and abs(r_r) < 1e-12


def _isolated(r_h, r_r, flows=(0.0,) * 5, drops=(1.6e6, 5.4e6, 1.0e6, 6.0e6, 4.0e5)):
    """The hypothesis the misfits pick for a residual held over the isolation window (scaled flows)."""
    fm = np.zeros(fmon.FM_SIZE)
    fm[fmon.FM_CMD] = sum(1 << c for c, q in enumerate(flows) if q != 0.0)      # commanded as the rise began
    he = _estimator_state(flows)
    for _ in range(50):
        fmon._misfits(fm, he, r_h, r_r, 1.0, 1.0, drops, A1, A2)
    return fmon.FAULT_NAMES[fmon.F_CLOSED + int(np.argmin(fm[fmon.FM_COST:fmon.FM_COST + fmon.N_HYP]))]


@pytest.mark.parametrize("c", range(5))
def test_each_stuck_closed_cartridge_has_its_own_signature(c):
    """The commanded cartridge passes nothing: the residual is minus its modelled flow along its port
    directions (valve 3 on both chambers, the others on one)."""
    q = 0.8                                    # scaled: 8e-5 m^3/s commanded through cartridge c only
    flows = tuple(q * hest.FLOW_SCALE if k == c else 0.0 for k in range(5))      # m^3/s
    assert _isolated(-D_HEAD[c] * q, -D_ROD[c] * q, flows) == f"v{c + 1} stuck closed"


@pytest.mark.parametrize("c", range(5))
def test_each_stuck_open_cartridge_has_its_own_signature(c):
    """Nothing commanded, a flow along cartridge c's drop: c stuck open (sizes not fixed by any model)."""
    q = 0.5
    assert _isolated(D_HEAD[c] * q, D_ROD[c] * q) == f"v{c + 1} stuck open"


def test_a_frozen_encoder_reads_as_the_motion_the_pressures_show():
    """The piston moves at v, the encoder says 0: both chambers see the displacement flow the model lacks,
    (-A1 v, +A2 v), which no single cartridge gives."""
    v = 0.01 / hest.FLOW_SCALE
    assert _isolated(-A1 * v, A2 * v) == "encoder frozen"
    assert _isolated(A1 * v, -A2 * v) == "encoder frozen"


def _watch(readings, references, ps=7e6, stale=0.01, fm=None):
    """The encoder watch over a sequence of samples (supply setting 7 MPa): FM_STALE after each."""
    mp = np.zeros(fmon.MP_SIZE)
    mp[fmon.MP_ON], mp[fmon.MP_STALE], mp[fmon.MP_SUPPLY] = 1.0, stale, 0.6
    fm = np.zeros(fmon.FM_SIZE) if fm is None else fm
    flags = []
    for q, qd in zip(readings, references):
        fmon.watch_encoder(mp, fm, q, qd, ps, 0.0, 7e6)
        flags.append(fm[fmon.FM_STALE])
    return np.array(flags)


def test_the_encoder_watch_flags_a_reading_that_stops_counting_while_the_reference_moves():
    """The reference moves 0.35 rad/s (1 ms samples): a reading held from sample 10 is flagged once the
    reference has gone stale_angle (0.01 rad, 29 samples) past it, and no longer once it counts again; a
    reading that follows the motion on a 16-bit encoder's counts, one held while the reference rests, a held
    reading with the supply gone (the supply check's) and the watch turned off are not flagged."""
    ref = -0.15 + 3.5e-4 * np.arange(200)
    counts = np.round(ref / 9.59e-5) * 9.59e-5
    held = np.where((np.arange(200) < 10) | (np.arange(200) >= 150), counts, counts[9])
    flags = _watch(held, ref)
    k = int(np.flatnonzero(flags)[0])
    assert abs((ref[k] - ref[9]) - 0.01) <= 3.5e-4 and np.all(flags[k:150] == 1.0) and np.all(flags[150:] == 0.0)
    assert not np.any(_watch(counts, ref))
    assert not np.any(_watch(np.full(200, -0.15), np.full(200, -0.1)))
    assert not np.any(_watch(held, ref, ps=1e6)) and not np.any(_watch(held, ref, stale=0.0))
    # after an alarm, the watch's or the residuals', a reading that changes rules the encoder out of the
    # isolation; one that stays frozen keeps it in
    for watched in (1.0, 0.0):
        fm = np.zeros(fmon.FM_SIZE)
        _watch(held[:50], ref[:50], fm=fm)
        fm[fmon.FM_WATCHED], fm[fmon.FM_CODE] = watched, fmon.F_UNISOLATED
        _watch(held[50:100], ref[50:100], fm=fm)
        assert fm[fmon.FM_COST + 10] == 0.0
        _watch(held[100:], ref[100:], fm=fm)
        assert fm[fmon.FM_COST + 10] >= 1e30


def test_after_the_watch_a_tie_with_the_encoder_names_the_encoder():
    """Lowering by regeneration with the rod vented (its residual weight 0), a frozen encoder's head residual
    fits valve 2 stuck open exactly as well: the residuals' alarm names the first, the watch's the encoder."""
    fm = np.zeros(fmon.FM_SIZE)
    for _ in range(50):
        fmon._misfits(fm, _estimator_state(), 0.5, 0.0, 1.0, 0.0, (1.6e6, 5.4e6, 1.0e6, 6.0e6, 4.0e5), A1, A2)
    assert fm[fmon.FM_COST + 6] == fm[fmon.FM_COST + 10]            # v2 open and the encoder: a tie
    assert fmon.FAULT_NAMES[fmon.F_CLOSED + fmon.isolate(fm)] == "v2 stuck open"
    fm[fmon.FM_WATCHED] = 1.0
    assert fmon.FAULT_NAMES[fmon.F_CLOSED + fmon.isolate(fm)] == "encoder frozen"


def test_a_frozen_encoder_mid_extension_is_a_controlled_stop_within_0_05_rad():
    """The encoder holds its count at 1.5 s as the boom rises at 0.35 rad/s: the watch raises the alarm
    within 0.05 s, the encoder is named, and the boom, driven by a law that sees no motion, is stopped with
    its cartridges shut within 0.05 rad of where it was stopped (by the residuals alone: 0.057 rad, the
    boom at 1.4 rad/s when stopped)."""
    r = _run(['faults=[{kind = "dropout", target = "boom.q", start = 1.5}]', "run.duration=2.5"])
    m = r.summary["monitor"]
    assert m["boom"]["isolated"] == "encoder frozen" and m["isolated_correctly"] == 1.0
    assert m["detection_delay_s"] < 0.05 and m["boom"]["stop_drift_rad"] < 0.05


def _run(sets=(), path=PAPER):
    sim = Simulation(load_scenario(path, list(sets)))
    return sim.run()


@pytest.mark.parametrize("scenario", ["paper_boom_50lb.toml", "three_joints_shared_supply.toml",
                                      "modes_tour.toml"])
def test_no_alarm_on_the_fault_free_shipped_scenarios(scenario):
    r = _run(path=SCENARIOS / scenario)
    m = r.summary["monitor"]
    assert m["alarm"] == 0 and m["false_alarm"] == 0, m
    assert all(np.nanmax(r.column(f"ctrl.{j}.fault_alarm")) == 0.0 for j in m if isinstance(m[j], dict))


def test_a_stuck_valve_2_is_named_and_the_extension_finished_through_valves_4_and_3():
    """Valve 2 (supply -> head) jams shut at 1.2 s, a third into the boom's raise: pv-arc names it within
    0.3 s of its next command and joins the chambers through valve 3 fed by valve 4 (F = P (A1 - A2)): the
    raise reaches its reference and holds, the lowering runs by regeneration (no valve 2 needed)."""
    r = _run(path=SCENARIOS / "paper_boom_50lb_v2_stuck.toml")
    m = r.summary["monitor"]
    assert m["boom"]["isolated"] == "v2 stuck closed" and m["isolated_correctly"] == 1.0
    assert 0.0 <= m["detection_delay_s"] <= 0.3
    t, q, ref = r.column("time_s"), r.column("boom.q_rad"), r.column("ctrl.boom.q_ref_rad")
    mode = r.column("ctrl.boom.mode")
    assert np.any(mode == r.mode_names.index("extend_differential"))
    after = (t >= 2.0)
    assert np.max(np.abs(q - ref)[after]) < 0.02
    assert np.all(r.column("boom.u_v2_V")[t > m["boom"]["isolated_s"] + 0.002] == 0.0)   # not commanded again
    assert np.isnan(m["boom"]["stop_s"])


def test_valve_3_stuck_shut_mid_lowering_is_named_within_0_3_s_though_the_rod_cavitates():
    """Valve 3 (head -> rod) jams shut at 7.0 s as the boom lowers by regeneration: the rod, fed by nothing,
    falls to vapour, where eq. 2 does not hold; but the model has it filling through valve 3, and the missing
    inflow is the rod's residual: pv-arc names valve 3 within 0.3 s (0.254 s on this plant of the fault
    sweep; 0.904 s with the rod's residual dropped whenever the rod is below P_VALID)."""
    r = _run(['faults=[{kind = "stuck_closed", target = "boom.v3", start = 7.0}]',
              "plant.payload=33.079683009577955", "hydraulics.fluid.bulk_modulus=1011850041.1865652", "run.seed=2"])
    m = r.summary["monitor"]
    assert m["boom"]["isolated"] == "v3 stuck closed" and m["isolated_correctly"] == 1.0
    assert 0.0 <= m["detection_delay_s"] <= 0.3, m
    t = r.column("time_s")
    assert np.min(r.column("boom.p_rod_Pa")[(t > 7.0) & (t < 7.0 + m["detection_delay_s"])]) < hest.P_VALID


def test_with_no_route_left_the_joint_stops_where_it_is_and_the_run_says_so():
    """Valve 3 and valve 2 both gone is two faults; one with no route on its own is valve 2 stuck shut under
    a load the joined chambers cannot lift (F / (A1 - A2) above the supply): the monitor names it and the
    boom holds on its shut cartridges within 0.01 rad of where the stop began."""
    r = _run(["plant.payload=45.36", "control.pv-arc.modes.force_margin=4000.0",
              'faults=[{kind = "stuck_closed", target = "boom.v2", start = 1.2}]'])
    m = r.summary["monitor"]
    assert m["boom"]["isolated"] == "v2 stuck closed"
    # stopped as soon as it is named (no route), not later by monitor.stop_error as it fell behind
    assert 0.0 < m["boom"]["stop_s"] - m["boom"]["isolated_s"] < 0.01 and m["boom"]["stop_drift_rad"] < 0.01
    t = r.column("time_s")
    stopped = r.column("ctrl.boom.fault_stop") == 1.0
    assert all(np.all(r.column(f"boom.u_v{c}_V")[stopped] == 0.0) for c in range(1, 6))
    assert r.summary["status"] == "completed" and np.any(stopped & (t > 3.0))


def test_a_dead_transducer_and_a_lost_supply_are_named():
    r = _run(path=SCENARIOS / "paper_boom_50lb_p1_dropout.toml")
    assert r.summary["monitor"]["boom"]["isolated"] == "head pressure transducer"
    r = _run(['faults=[{kind = "relief_stuck_open", target = "supply", start = 4.5}]', "run.duration=6.0"])
    m = r.summary["monitor"]
    assert m["boom"]["isolated"] == "supply" and m["isolated_correctly"] == 1.0 and m["detection_delay_s"] < 0.3
    assert m["boom"]["stop_drift_rad"] < 0.01              # held on its shut cartridges, not let down


def test_the_baselines_have_no_monitor_and_pv_arc_can_turn_it_off():
    for controller in ("4way-arc", "pid"):
        r = _run([f"control.controller={controller}", "run.duration=0.5"])
        assert "monitor" not in r.summary and not any(c.endswith(".fault_alarm") for c in r.telemetry_shown)
    r = _run(["control.pv-arc.monitor.enabled=0", "run.duration=0.5"])
    assert "monitor" not in r.summary


@pytest.mark.parametrize("setting,field", [
    ("control.pv-arc.monitor.threshold=-1.0", "control.pv-arc.monitor.threshold"),
    ("control.pv-arc.monitor.confirm=0.1", "control.pv-arc.monitor.confirm"),
])
def test_a_bad_monitor_setting_is_one_line_naming_it(setting, field, capsys):
    assert_input_error(main(["check", str(PAPER), "--set", setting]), capsys, field)


def test_the_recording_logs_what_the_monitor_found_in_the_faults_tab(tmp_path):
    from test_recording import _blueprint, text_log

    out = tmp_path / "v2"
    assert main(["run", str(SCENARIOS / "paper_boom_50lb_v2_stuck.toml"), "--set", "run.duration=2.0",
                 "--out", str(out), "--quiet"]) == 0
    lines = [text for _, text in text_log(out / "recording.rrd", "/monitor/log")]
    assert lines == ["boom: alarm", "boom: v2 stuck closed"]
    origins = {v["space_origin"][0] for v in _blueprint(out / "recording.rrd").values() if "space_origin" in v}
    assert {"/monitor/log", "/boom/monitor/residual", "/boom/monitor/state", "/boom/monitor/code"} <= origins
