"""Regenerate docs/results.md: the paper cycle at 0, 50 and 100 lb with every controller, the three
uncertainty sweeps' percentiles and pv-arc's false alarms over them, and the fault sweep's table, all
measured afresh (about 14 minutes on 2 cores).

    uv run --extra report python docs/scripts/results.py [--runs DIR] [--out docs/results.md]

Every number on the page comes from the runs and sweeps this script starts (or finds finished in --runs:
a sweep carries on where it stopped, and a finished run is never run again while the code is the same).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
PAYLOADS = (("0 lb", "paper_boom_0lb"), ("50 lb", "paper_boom_50lb"), ("100 lb", "paper_boom_100lb"))
CONTROLLERS = ("pv-arc", "4way-arc", "pid")
SWEEPS = (("plant_uncertainty", "the paper cycle on 200 plants of the uncertainty set"),
          ("plant_uncertainty_extended", "the same 200 plants with what the controllers' model lacks on top"),
          ("three_joints_uncertainty", "all three joints at once on one 21 L/min pump, the extended plants"))


def _boomsim(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "boomsim.cli", *args], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)


def _table(path: Path) -> dict:
    import pyarrow.parquet as pq
    t = pq.read_table(path)
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def _pct(v: np.ndarray, less_is_worse: bool = False) -> tuple[float, float, float]:
    v = v[np.isfinite(v)]
    if less_is_worse:
        return float(np.median(v)), float(np.percentile(v, 5)), float(v.min())
    return float(np.median(v)), float(np.percentile(v, 95)), float(v.max())


def _fmt(x: float) -> str:
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 1:
        return f"{x:.2f}"
    return f"{x:.4f}"


def paper_table(runs: Path) -> list[str]:
    rows = ["| payload | controller | max boom error [rad] | RMS error [rad] | supply energy, constant pressure [J] "
            "| supply energy, load sensing [J] | supply power at rest [W] |", "|---|---|---|---|---|---|---|"]
    for label, name in PAYLOADS:
        out = runs / name
        _boomsim("compare", f"scenarios/{name}.toml", "--out", str(out), "--quiet")
        base = None
        for c in CONTROLLERS:
            s = json.loads((out / c / "summary.json").read_text())
            boom, e = s["joints"]["boom"], s["energy"]
            cp = e["supply_cp_J"]
            base = cp if c == "4way-arc" else base
            rows.append(f"| {label} | {c} | {boom['max_abs_error_rad']:.4f} | {boom['rms_error_rad']:.4f} | "
                        f"{cp:.0f} | {e['supply_ls_J']:.0f} | {s.get('hold', {}).get('supply_cp_W', 0.0):.2f} |")
        pv = json.loads((out / "pv-arc" / "summary.json").read_text())["energy"]["supply_cp_J"]
        rows[-3] = rows[-3].replace(f"| {pv:.0f} |", f"| {pv:.0f} ({100 * pv / base:.0f} % of 4way-arc) |")
    return rows


def sweep_table(runs: Path, name: str, reuse: bool) -> tuple[list[str], dict]:
    out = runs / name
    if not (reuse and (out / "results.parquet").is_file()):
        _boomsim("sweep", f"sweeps/{name}.toml", "--out", str(out), "--quiet")
    t = _table(out / "results.parquet")
    joints = [j for j in ("swing", "boom", "stick") if np.any(np.isfinite(
        t.get(f"joints.{j}.max_abs_error_rad", np.array([np.nan])).astype(float)))]
    head = ["controller"] + [f"max {j} error [rad]" for j in joints] + [
        "constant-pressure energy [J]", "load-sensing energy [J]", "supply power at rest [W]"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    facts = {}
    for c in dict.fromkeys(t["controller"]):
        sel = (t["controller"] == c) & (t["status"] == "completed")
        cells = [c]
        for col in [f"joints.{j}.max_abs_error_rad" for j in joints] + ["energy.supply_cp_J", "energy.supply_ls_J",
                                                                        "hold.supply_cp_W"]:
            v = t[col][sel].astype(float) if col in t else np.array([np.nan])
            cells.append(" / ".join(_fmt(x) for x in _pct(v)))
        rows.append("| " + " | ".join(cells) + " |")
        facts[c] = {"runs": int(np.count_nonzero(t["controller"] == c)), "completed": int(np.count_nonzero(sel))}
        for kind in ("constant_pressure", "load_sensing"):
            col = f"saving_vs.pid.{kind}_percent"
            if c == "pv-arc" and col in t:
                ratio = 1.0 - t[col][sel].astype(float) / 100.0
                facts[c][kind] = _pct(ratio)
        if c == "pv-arc" and "monitor.false_alarm" in t:
            facts[c]["false_alarms"] = int(np.nansum(t["monitor.false_alarm"][sel].astype(float)))
        if c == "pv-arc":
            for j in joints:
                err = t[f"joints.{j}.max_abs_error_rad"][sel].astype(float)
                facts[c][f"{j}_within_0.01"] = int(np.count_nonzero(err <= 0.01))
                facts[c][f"{j}_within_0.02"] = int(np.count_nonzero(err <= 0.02))
                sw = t.get(f"joints.{j}.mode_switches_per_segment_max")
                if sw is not None:
                    facts[c][f"{j}_switches_max"] = int(np.nanmax(sw[sel].astype(float)))
    return rows, facts


def fault_section(runs: Path, reuse: bool) -> list[str]:
    """sweeps/faults_paper.toml: per fault (kind and target), over its onsets and plants, what pv-arc's
    monitor detected and named, and what the rest of the cycle cost each controller."""
    out = runs / "faults_paper"
    if not (reuse and (out / "results.parquet").is_file()):
        _boomsim("sweep", "sweeps/faults_paper.toml", "--out", str(out), "--quiet")
    t = _table(out / "results.parquet")
    kinds = list(dict.fromkeys(zip(t["faults.0.target"], t["faults.0.kind"])))
    head = ["fault", "runs", "pv-arc detected", "delay median / worst [s]", "named correctly",
            *(f"{c}: max error after, median / worst [rad]" for c in CONTROLLERS),
            *(f"{c}: energy after [J]" for c in CONTROLLERS)]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for target, kind in sorted(kinds):
        cells = [f"{target} {kind}"]
        one = (t["faults.0.target"] == target) & (t["faults.0.kind"] == kind)
        pv = one & (t["controller"] == "pv-arc")
        delay = t["monitor.detection_delay_s"][pv].astype(float)
        found = delay[np.isfinite(delay)]
        cells += [str(int(np.count_nonzero(pv))), f"{len(found)}",
                  f"{np.median(found):.3f} / {found.max():.3f}" if len(found) else "-",
                  f"{int(np.nansum(t['monitor.isolated_correctly'][pv].astype(float)))}"]
        errs, energies = [], []
        for c in CONTROLLERS:
            sel = one & (t["controller"] == c) & (t["status"] == "completed")
            err = t["joints.boom.max_abs_error_after_fault_rad"][sel].astype(float)
            en = t["energy.supply_cp_after_fault_J"][sel].astype(float)
            ok = np.isfinite(err)
            errs.append(f"{np.median(err[ok]):.4f} / {err[ok].max():.4f}" if ok.any() else "not applied")
            energies.append(f"{np.median(en[ok]):.0f}" if ok.any() else "-")
        rows.append("| " + " | ".join(cells + errs + energies) + " |")
    pv = t["controller"] == "pv-arc"
    false = int(np.nansum(t["monitor.false_alarm"][pv].astype(float)))
    stops = t["monitor.boom.stop_drift_rad"][pv].astype(float)
    stops = stops[np.isfinite(stops)]
    return ["## `sweeps/faults_paper.toml`", "",
            "One fault at a time on the 50 lb cycle, at three onsets (mid-extension 1.5 s, holding 4.5 s, "
            "mid-lowering 7.0 s) on two plants of the uncertainty set; the baselines get each cartridge's fault "
            "on the edge of their spool in its place (the cross port, v3, has none: not applied). Detection delay: "
            "from a cartridge's first command after the fault started (other faults: from the start); a fault "
            "pv-arc never commands through is not seen, and costs nothing. Errors and energy from the fault on.",
            "", *rows, "",
            f"Alarms before the fault: {false} of {int(np.count_nonzero(pv))} pv-arc runs. Controlled stops: "
            f"{len(stops)}, the boom moved at most {stops.max() if len(stops) else 0.0:.4f} rad from where each "
            "began.", ""]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, default=ROOT / "runs" / "results", help="where the runs and sweeps go")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    p.add_argument("--reuse", action="store_true", help="read a sweep's results.parquet found in --runs as it is "
                   "(its sweep.json names the versions it ran with), without carrying it on")
    args = p.parse_args()
    lines = ["# Results", "",
             "Every table on this page is written by `docs/scripts/results.py` from runs it starts "
             "(`uv run --extra report python docs/scripts/results.py`, about 12 minutes on 2 cores). The plant "
             "differs from the controllers' nominal model in every run (see [the plant](plant.md)); the baselines "
             "drive a four-way spool of the same size in place of the programmable valve.", "",
             "## The paper's cycle", "",
             "`scenarios/paper_boom_*lb.toml`: boom extend, stop, retract, stop in 10 s (Yao & DeBoer, Figs. 3-4), "
             "swing and stick held. Energy is the supply's, pump flow times the pressure from pump to tank "
             "(constant pressure), or priced at the highest working pressure plus a 0.5 MPa margin (load sensing).",
             "", *paper_table(args.runs), ""]
    for name, what in SWEEPS:
        rows, facts = sweep_table(args.runs, name, args.reuse)
        pv = facts.get("pv-arc", {})
        lines += [f"## `sweeps/{name}.toml`", "", f"{what[0].upper() + what[1:]}; median / 95th percentile / worst over "
                  f"the plants ({pv.get('completed', 0)} of {pv.get('runs', 0)} pv-arc runs completed).", "",
                  *rows, ""]
        notes = []
        if "constant_pressure" in pv:
            cp, ls = pv["constant_pressure"], pv["load_sensing"]
            notes.append(f"Paired on the same plant, pv-arc draws {cp[0]:.2f} / {cp[1]:.2f} / {cp[2]:.2f} of the "
                         f"PID's constant-pressure energy and {ls[0]:.2f} / {ls[1]:.2f} / {ls[2]:.2f} of its "
                         "load-sensing energy (median / 95th percentile / worst).")
        within = [f"{j} {pv[f'{j}_within_0.01']} / {pv[f'{j}_within_0.02']}" for j in ("swing", "boom", "stick")
                  if f"{j}_within_0.01" in pv]
        if within:
            notes.append("pv-arc plants within 0.01 / 0.02 rad: " + ", ".join(within) + ".")
        switches = [f"{j} {pv[f'{j}_switches_max']}" for j in ("swing", "boom", "stick") if f"{j}_switches_max" in pv]
        if switches:
            notes.append("Most mode switches in one move: " + ", ".join(switches) + ".")
        if "false_alarms" in pv:
            notes.append(f"pv-arc's fault monitor raised an alarm on {pv['false_alarms']} of these "
                         f"{pv.get('completed', 0)} fault-free plants.")
        lines += [" ".join(notes), ""]
    lines += fault_section(args.runs, args.reuse)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
