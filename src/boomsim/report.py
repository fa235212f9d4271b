"""Figures and comparisons of finished runs (`boomsim report`, `boomsim compare`).

Per run, `figure.png` in the spirit of the paper's Figs. 3-4 for each moving joint: reference and actual
angle, tracking error, chamber and supply pressures, valve commands, working mode, and the cumulative supply
energy with the load-sensing line. For several runs, `comparison.png` and `comparison.json`: energies,
errors and the saving of each run against the four-way ARC (and PID) baselines when they are present. A
baseline counts only for runs of the same scenario and payload; each such run's summary.json also gets
`energy.saving_percent` = {baseline: {constant_pressure, load_sensing}}.

Needs matplotlib (the `report` extra).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from boomsim.errors import InputError, first_line
from boomsim.output import claim, read_signals, save_figure, write_json

BASELINES = ("4way-arc", "pid")


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise InputError("report", "needs matplotlib: install the 'report' extra "
                         "(uv run --extra report boomsim report ...)") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def load_run(run_dir: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A run folder's summary and signals; a damaged or foreign folder is an InputError naming the file."""
    run_dir = Path(run_dir)
    if not (run_dir / "summary.json").is_file() or not (run_dir / "signals.parquet").is_file():
        raise InputError(str(run_dir), "not a run folder: summary.json and signals.parquet expected")
    path = run_dir / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(str(path), f"not a readable summary: {first_line(exc)}") from None
    needed = ("scenario", "controller", "payload_kg", "status", "energy", "joints")
    if not isinstance(summary, dict) or not all(k in summary for k in needed) \
            or not isinstance(summary["joints"], dict) or not isinstance(summary["energy"], dict):
        raise InputError(str(path), f"not a boomsim summary: expected the fields {', '.join(needed)}")
    try:
        sig = read_signals(run_dir / "signals.parquet")
    except Exception as exc:   # pyarrow's errors for a truncated or foreign file are of several kinds
        raise InputError(str(run_dir / "signals.parquet"), f"not readable: {first_line(exc)}") from None
    missing = [c for c in ["time_s", "supply.p_Pa", "energy.supply_cp_J"] + [f"{j}.q_rad" for j in summary["joints"]]
               if c not in sig]
    if missing:
        raise InputError(str(run_dir / "signals.parquet"), f"not the signals of this summary: no {missing[0]}")
    return summary, sig


def _moving_joints(summary, sig) -> list[str]:
    joints = []
    for j in summary["joints"]:
        ref = sig.get(f"ctrl.{j}.q_ref_rad")
        q = sig[f"{j}.q_rad"]
        if ref is not None and np.all(np.isnan(ref)):
            continue
        if np.ptp(ref if ref is not None else q) > 1e-3:
            joints.append(j)
    return joints or list(summary["joints"])[:1]


def run_figure(run_dir: Path) -> Path:
    """Write run_dir/figure.png (module doc) and return its path."""
    plt = _pyplot()
    summary, sig = load_run(run_dir)
    claim(run_dir, ["figure.png"], where=str(run_dir))         # before the drawing: a foreign file fails now
    joints = _moving_joints(summary, sig)
    t = sig["time_s"]
    fig, axes = plt.subplots(6, len(joints), figsize=(6.5 * len(joints), 13), sharex=True, squeeze=False)
    for col, j in enumerate(joints):
        ax = axes[:, col]
        ref = sig.get(f"ctrl.{j}.q_ref_rad")
        ax[0].plot(t, sig[f"{j}.q_rad"], label="actual")
        if ref is not None:
            ax[0].plot(t, ref, "--", label="reference")
            ax[1].plot(t, sig[f"{j}.q_rad"] - ref)
        ax[0].set_ylabel(f"{j} angle [rad]")
        ax[0].legend(loc="best", fontsize=8)
        ax[1].set_ylabel("tracking error [rad]")
        ax[2].plot(t, sig[f"{j}.p_head_Pa"] / 1e6, label="P1 head")
        ax[2].plot(t, sig[f"{j}.p_rod_Pa"] / 1e6, label="P2 rod")
        ax[2].plot(t, sig["supply.p_Pa"] / 1e6, ":", label="supply")
        ax[2].set_ylabel("pressure [MPa abs]")
        ax[2].legend(loc="best", fontsize=8)
        for c in range(1, 6):
            ax[3].plot(t, sig[f"{j}.u_v{c}_V"], label=f"valve {c}")
        ax[3].set_ylabel("valve command [V]")
        ax[3].legend(loc="best", fontsize=7, ncol=5)
        mode = sig.get(f"ctrl.{j}.mode")
        if mode is not None:
            ax[4].step(t, mode, where="post")
            names = summary["joints"][j].get("time_in_mode_s", {})
            ax[4].set_title("modes: " + ", ".join(names), fontsize=8)
        ax[4].set_ylabel("mode index")
        ax[5].plot(t, sig["energy.supply_cp_J"] / 1e3, label="constant-pressure supply")
        ax[5].plot(t, sig["energy.supply_ls_J"] / 1e3, "--", label="load-sensing supply")
        ax[5].set_ylabel("energy [kJ]")
        ax[5].set_xlabel("time [s]")
        ax[5].legend(loc="best", fontsize=8)
        for a in ax:
            a.grid(True, alpha=0.3)
    e = summary["energy"]
    fig.suptitle(f"{summary['scenario']}: {summary.get('controller', '')}, payload {summary['payload_kg']:.1f} kg; "
                 f"supply {e['supply_cp_J']:.0f} J (LS {e['supply_ls_J']:.0f} J)", fontsize=11)
    fig.tight_layout()
    path = save_figure(fig, Path(run_dir) / "figure.png", where=str(run_dir), dpi=90)
    plt.close(fig)
    return path


def comparison(run_dirs: list[Path], out_dir: Path) -> dict:
    """comparison.json and comparison.png over several runs (module doc)."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("--out", f"{out_dir} exists and is not a folder")
    if out_dir.is_dir():
        claim(out_dir, ["comparison.png", "comparison.json"])
    plt = _pyplot()
    rows = []
    for d in run_dirs:
        summary, sig = load_run(d)
        joints = _moving_joints(summary, sig)
        rows.append({
            "run": str(d), "scenario": summary["scenario"], "controller": summary.get("controller", ""),
            "payload_kg": summary["payload_kg"], "status": summary["status"],
            "valve_block": summary.get("valve_block", "programmable"),
            "sim_time_s": summary.get("sim_time_s"),
            "supply_cp_J": summary["energy"]["supply_cp_J"], "supply_ls_J": summary["energy"]["supply_ls_J"],
            "max_abs_error_rad": {j: summary["joints"][j].get("max_abs_error_rad") for j in joints},
            "rms_error_rad": {j: summary["joints"][j].get("rms_error_rad") for j in joints},
            "_t": sig["time_s"], "_err": {j: sig[f"{j}.q_rad"] - sig[f"ctrl.{j}.q_ref_rad"]
                                          for j in joints if f"ctrl.{j}.q_ref_rad" in sig
                                          and not np.all(np.isnan(sig[f"ctrl.{j}.q_ref_rad"]))},
        })
    for r in rows:
        for base in BASELINES:
            # a saving only between completed runs of the same scenario, payload and length
            ref = next((b for b in rows if b["controller"] == base and b["scenario"] == r["scenario"]
                        and b["payload_kg"] == r["payload_kg"] and b["status"] == "completed"
                        and b["sim_time_s"] == r["sim_time_s"]), None)
            if ref is None or ref["supply_cp_J"] <= 0 or r["status"] != "completed":
                continue
            r.setdefault("saving_percent", {})[base] = {
                "constant_pressure": 100.0 * (1.0 - r["supply_cp_J"] / ref["supply_cp_J"]),
                "load_sensing": 100.0 * (1.0 - r["supply_ls_J"] / ref["supply_ls_J"]) if ref["supply_ls_J"] > 0 else None,
            }
        if "saving_percent" in r:
            path = Path(r["run"]) / "summary.json"
            summary = json.loads(path.read_text())
            summary["energy"]["saving_percent"] = r["saving_percent"]
            write_json(path, summary)
    fig, (ax_e, ax_err) = plt.subplots(1, 2, figsize=(14, 5.5))
    # the accuracy each energy was bought at, and on which valve, under its bar
    valve = {"programmable": "programmable valve", "four_way_spool": "four-way spool"}
    labels = [f"{r['controller']}, {r['payload_kg']:.0f} kg\n{valve.get(r['valve_block'], r['valve_block'])}\n"
              + ", ".join(f"{j} {e:.4f} rad" for j, e in r["max_abs_error_rad"].items() if e is not None)
              for r in rows]
    x = np.arange(len(rows))
    # one colour per controller, the same as in every other figure; the supply price by the fill
    seen = list(dict.fromkeys(r["controller"] for r in rows))
    colours = [controller_style(r["controller"], seen)["color"] for r in rows]
    ax_e.bar(x - 0.2, [r["supply_cp_J"] / 1e3 for r in rows], 0.4, color=colours)
    ax_e.bar(x + 0.2, [r["supply_ls_J"] / 1e3 for r in rows], 0.4, color=colours, alpha=0.45, hatch="//",
             edgecolor="white")
    ax_e.set_xticks(x, labels, fontsize=8)
    ax_e.set_ylabel("supply energy over the run [kJ]")
    from matplotlib.patches import Patch           # the fill says the price, whatever the controller's colour
    ax_e.legend(handles=[Patch(facecolor="0.35", label="constant pressure"),
                         Patch(facecolor="0.35", alpha=0.45, hatch="//", edgecolor="white", label="load sensing")],
                loc="upper left", bbox_to_anchor=(0.0, -0.22), ncol=2, fontsize=8, frameon=False)
    dashes = ("-", "--", ":", "-.")
    for r in rows:
        style = controller_style(r["controller"], seen)
        for k, (j, e) in enumerate(r["_err"].items()):
            # markers every few hundred samples: lines that coincide stay visible
            ax_err.plot(r["_t"], e, color=style["color"], linestyle=dashes[k % len(dashes)], marker=style["marker"],
                        markevery=max(1, len(e) // 12), markersize=4, linewidth=1.2,
                        label=f"{r['controller']}, {j}")
    ax_err.set_xlabel("time [s]")
    ax_err.set_ylabel("tracking error, actual - reference [rad]")
    if ax_err.get_legend_handles_labels()[0]:
        ax_err.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)   # off the data
    for a in (ax_e, ax_err):
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out_dir / "comparison.png", dpi=90)
    plt.close(fig)
    clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    write_json(out_dir / "comparison.json", clean)
    return {"runs": clean}


# ---------------------------------------------------------------------------------------------------- sweeps

def _sweep_table(out_dir: Path) -> tuple[dict[str, np.ndarray], dict]:
    import pyarrow.parquet as pq

    path = Path(out_dir) / "results.parquet"
    if not path.is_file():
        raise InputError(str(out_dir), "not a sweep folder: results.parquet expected")
    try:
        table = pq.read_table(path)
        info = json.loads((table.schema.metadata or {}).get(b"boomsim.sweep", b"{}"))
    except Exception as exc:    # pyarrow raises several kinds for a truncated or foreign file
        raise InputError(str(path), f"cannot read the results table: {first_line(exc)}") from None
    return {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}, info


def sweep_metrics(columns, info: dict) -> list[str]:
    """The figures' metrics: the sweep's [report] metrics, else every joint's max error that was measured,
    both supply energies and the paired savings against each baseline."""
    if info.get("metrics"):
        return [m for m in info["metrics"] if m in columns]
    out = [c for c in columns if c.startswith("joints.") and c.endswith(".max_abs_error_rad")
           and np.any(np.isfinite(columns[c].astype(float)))]
    out += [c for c in ("energy.supply_cp_J", "energy.supply_ls_J") if c in columns]
    out += [c for c in columns if c.startswith("saving_vs.") and np.any(np.isfinite(columns[c].astype(float)))]
    return out


_QUANTITIES = {
    "max_abs_error_rad": "max {j} error [rad]", "rms_error_rad": "RMS {j} error [rad]",
    "q_min_rad": "least {j} angle [rad]", "q_max_rad": "largest {j} angle [rad]",
    "p_head_max_Pa": "peak {j} head pressure [Pa]", "p_rod_max_Pa": "peak {j} rod pressure [Pa]",
    "mode_switches": "{j} mode switches", "mode_switches_per_segment_max": "most {j} mode switches in a move",
    "work_J": "{j} work [J]", "friction_loss_J": "{j} friction loss [J]", "end_stop_time_s": "{j} time at an end stop [s]",
}
_ENERGIES = {"supply_cp_J": "supply energy, constant pressure [J]", "supply_ls_J": "supply energy, load sensing [J]",
             "work_J": "work on the arm [J]", "losses_J": "losses [J]", "balance_residual": "energy balance residual",
             "loss_throttle_J": "throttling loss [J]", "loss_integration_J": "integration loss [J]"}
_KINDS = {"constant_pressure": "constant pressure", "load_sensing": "load sensing"}
#: one colour, marker and dash per controller in every figure (the registry's, then by first appearance)
_STYLES = [("#1f77b4", "o", "-"), ("#d62728", "s", "--"), ("#2ca02c", "^", ":"), ("#9467bd", "D", "-."),
           ("#ff7f0e", "v", "-"), ("#8c564b", "P", "--"), ("#e377c2", "X", ":")]
_ORDER = ["pv-arc", "4way-arc", "pid", "scripted", "constant"]


def metric_label(metric: str) -> str:
    """A summary column in words, with its unit: joints.boom.max_abs_error_rad -> 'max boom error [rad]'."""
    parts = metric.split(".")
    if parts[0] == "joints" and len(parts) == 3 and parts[2] in _QUANTITIES:
        return _QUANTITIES[parts[2]].format(j=parts[1])
    if parts[0] == "energy" and len(parts) == 2 and parts[1] in _ENERGIES:
        return _ENERGIES[parts[1]]
    if parts[0] == "saving_vs" and len(parts) == 3:
        kind = parts[2].removesuffix("_percent")
        return f"saving against {parts[1]}, {_KINDS.get(kind, kind)} [%]"
    if metric == "hold.supply_cp_W":
        return "supply power at rest, constant pressure [W]"
    if metric == "hold.supply_ls_W":
        return "supply power at rest, load sensing [W]"
    return metric


def controller_style(controller: str, seen: list[str] | None = None) -> dict:
    """matplotlib keywords (colour, marker, dashes) of a controller, the same in every figure."""
    if controller in _ORDER:
        k = _ORDER.index(controller)
    else:
        k = len(_ORDER) + (seen.index(controller) if seen and controller in seen else 0)
    color, marker, dash = _STYLES[k % len(_STYLES)]
    return {"color": color, "marker": marker, "linestyle": dash}


def _self_saving(metric: str, controller: str) -> bool:
    """A baseline's saving against itself (always 0): kept in the table, left out of figures and percentiles."""
    return metric.startswith(f"saving_vs.{controller}.")


def sweep_figures(out_dir: Path) -> list[Path]:
    """Figures of a sweep from its results table alone (`boomsim sweep-report DIR`):

    - `sweep_<axis>.png` for each numeric grid axis: every metric against the axis, one line per controller
      (the median over the other axes, shaded between their least and largest value);
    - `sweep_distributions.png` when there are random axes: each metric's distribution per controller (box:
      quartiles, whiskers 5th-95th percentile, dots beyond), savings paired on the same plant sample."""
    plt = _pyplot()
    cols, info = _sweep_table(out_dir)
    ok = cols["status"] == "completed"
    controllers = info.get("controllers") or sorted(set(cols["controller"]))
    metrics = sweep_metrics(cols, info)
    paths = []
    if not metrics or not np.any(ok):
        return paths

    def grid(n):
        ncol = 2 if n > 1 else 1
        nrow = (n + ncol - 1) // ncol
        fig, axes = plt.subplots(nrow, ncol, figsize=(6.2 * ncol, 3.4 * nrow), squeeze=False)
        for a in axes.flat[n:]:
            a.set_visible(False)
        return fig, axes.flat

    for axis in info.get("axes", []):
        if axis["random"] or not axis["numeric"]:
            continue
        xcol = f"axis.{axis['name']}"
        xs = np.unique(cols[xcol][ok].astype(float))
        if len(xs) < 2:
            continue
        fig, axes = grid(len(metrics))
        for ax, m in zip(axes, metrics):
            for c in controllers:
                if _self_saving(m, c):
                    continue
                sel = ok & (cols["controller"] == c)
                y = cols[m].astype(float)
                med, lo, hi = [], [], []
                for x in xs:
                    v = y[sel & (cols[xcol].astype(float) == x)]
                    v = v[np.isfinite(v)]
                    med.append(np.median(v) if len(v) else np.nan)
                    lo.append(v.min() if len(v) else np.nan)
                    hi.append(v.max() if len(v) else np.nan)
                if np.all(np.isnan(med)):
                    continue
                style = controller_style(c, controllers)
                ax.plot(xs, med, ms=4, label=c, mfc="none", **style)
                if np.any(np.array(hi) > np.array(lo)):
                    ax.fill_between(xs, lo, hi, color=style["color"], alpha=0.12)
            ax.set_xlabel(f"{axis['name']} ({', '.join(axis['keys'])}{', factor' if axis['scale'] else ''})",
                          fontsize=8)
            ax.set_ylabel(metric_label(m), fontsize=8)
            ax.grid(True, alpha=0.3)
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=max(1, len(labels)), fontsize=8, frameon=False)
        fig.suptitle(f"sweep {info.get('name', '')}: metrics against {axis['name']}", fontsize=10)
        fig.tight_layout(rect=(0, 0.05, 1, 1))                  # the legend below the panels, off the data
        path = save_figure(fig, Path(out_dir) / f"sweep_{axis['name']}.png", dpi=90)
        plt.close(fig)
        paths.append(path)
    if any(a["random"] for a in info.get("axes", [])):
        fig, axes = grid(len(metrics))
        for ax, m in zip(axes, metrics):
            data, labels = [], []
            for c in controllers:
                v = cols[m].astype(float)[ok & (cols["controller"] == c)]
                v = v[np.isfinite(v)]
                if len(v) and not _self_saving(m, c):
                    data.append(v)
                    labels.append(f"{c}\n(n={len(v)})")
            if data:
                box = ax.boxplot(data, whis=(5, 95), sym=".", patch_artist=True)
                for patch, c in zip(box["boxes"], [lab.split("\n")[0] for lab in labels]):
                    patch.set(facecolor=controller_style(c, controllers)["color"], alpha=0.35)
                ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
            ax.set_ylabel(metric_label(m), fontsize=8)
            ax.grid(True, alpha=0.3)
        n_samples = len(np.unique(cols["sample"]))
        fig.suptitle(f"sweep {info.get('name', '')}: {n_samples} plant samples; box = quartiles, whiskers "
                     "5th-95th percentile", fontsize=10)
        fig.tight_layout()
        path = save_figure(fig, Path(out_dir) / "sweep_distributions.png", dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def percentile_text(out_dir: Path) -> str:
    """`percentile_table` as an aligned text table: a row per metric, median / 95th / worst per controller."""
    rows = percentile_table(out_dir)
    metrics = list(dict.fromkeys(m for r in rows for m, v in r.items() if isinstance(v, dict)))
    head = ["metric (median / 95th percentile / worst)"] + [f"{r['controller']} ({r['runs']} runs"
                                                            + (f", {r['not_completed']} not completed)" if
                                                               r["not_completed"] else ")") for r in rows]
    body = [[metric_label(m)] + [" / ".join(f"{r[m][k]:.4g}" for k in ("median", "p95", "worst")) if m in r
                                 else "-" for r in rows] for m in metrics]
    widths = [max(len(line[i]) for line in [head, *body]) for i in range(len(head))]
    fmt = lambda line: "  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)   # noqa: E731
                                 for i, (cell, w) in enumerate(zip(line, widths))).rstrip()
    return "\n".join([fmt(head), "  ".join("-" * w for w in widths), *map(fmt, body)])


def percentile_table(out_dir: Path, metrics: list[str] | None = None) -> list[dict]:
    """Median, 95th percentile and worst value of each metric per controller over the completed runs
    (the worst of a saving is its least value), with the count of runs and of runs not completed."""
    cols, info = _sweep_table(out_dir)
    metrics = metrics or sweep_metrics(cols, info)
    rows = []
    for c in info.get("controllers") or sorted(set(cols["controller"])):
        mine = cols["controller"] == c
        ok = mine & (cols["status"] == "completed")
        row = {"controller": c, "runs": int(np.count_nonzero(mine)),
               "not_completed": int(np.count_nonzero(mine & ~ok))}
        for m in metrics:
            v = cols[m].astype(float)[ok]
            v = v[np.isfinite(v)]
            if not len(v) or _self_saving(m, c):
                continue
            saving = m.startswith("saving_vs.")
            row[m] = {"median": float(np.median(v)),
                      "p95": float(np.percentile(v, 5 if saving else 95)),
                      "worst": float(v.min() if saving else v.max())}
        rows.append(row)
    return rows
