"""A run's signal statistics, accumulated chunk by chunk, so the summary needs no copy of the whole run.

The run loop hands over each chunk of signal rows (at the run's internal row rate: every control sample,
and every recording sample if those are finer) and forgets it; `RunStats` keeps, per cylinder, the extremes
and the time at an end stop, and for a feedback controller's joints the tracking errors (max |e|, RMS),
the time in each working mode, the mode switches (in all, and the most in one motion segment: from the start
of one move of the joint's reference to the start of the next) and the supply energy each joint's valves
drew in each mode ((p_s - p_t)(Q_v2 + Q_v4), summed over rows times the row period). While every tracked
joint's reference is at rest (unchanged over a control period) it averages the supply power: what a
controller draws holding still, where a limit cycle shows. For a controller with a fault monitor (its
`fault_names`, indexed by `ctrl.<joint>.fault_isolated`) it keeps when the alarm was raised, what was named
and when, where a controlled stop (`ctrl.<joint>.fault_stop`) began and how far the joint moved from there, and
when the first fault's cartridge was first commanded after the fault started (`monitor`). A NaN in a signal propagates to its
extreme, as a NumPy reduction over the whole run would; a joint whose reference is NaN throughout (passive)
gets no tracking metrics.
"""

from __future__ import annotations

import math

import numpy as np


def _nan_min(a: float, b: float) -> float:
    return float(np.minimum(a, b))            # NaN propagates, as np.min over the whole run


def _nan_max(a: float, b: float) -> float:
    return float(np.maximum(a, b))


class RunStats:
    """Accumulates the statistics `cosim.summarize` reports (module doc). `update(rows)` per chunk."""

    def __init__(self, columns: list[str], cylinders, strokes, mode_names, p_tank: float, row_dt: float,
                 control_rows: int = 1, fault_start: float | None = None, fault_names=None,
                 fault_targets=None, fault_target: str | None = None):
        """fault_start: the time [s] the first fault acts (None: a run without faults); the tracking errors
        and the supply energy from then on are also kept (`tracking`: what the rest of the cycle cost).
        fault_names: the controller's monitor's names (None: no monitor), fault_targets: the component each
        names (a fault target's part after the cylinder: "v2", "p_head", "q"; "supply"); fault_target: the
        first fault's target."""
        self.columns = columns
        self.ix = {name: i for i, name in enumerate(columns)}
        self.cylinders = tuple(cylinders)
        self.strokes = dict(zip(self.cylinders, strokes))
        self.mode_names = mode_names
        self.p_tank = p_tank
        self.row_dt = row_dt
        self.rows = 0
        self.last_time = 0.0
        self.joint = {c: {"q_min": math.inf, "q_max": -math.inf, "ph_max": -math.inf, "pr_max": -math.inf,
                          "at_stop": 0} for c in self.cylinders}
        self.track = {c: {"any_ref": False, "err_max": -math.inf, "err_sq": 0.0, "n": 0, "modes": {},
                          "draw": {}, "last_mode": None, "was_moving": False,
                          "per_segment": np.zeros(1, dtype=np.int64)}     # switches in each move so far
                      for c in self.cylinders if f"ctrl.{c}.q_ref_rad" in self.ix}
        self.control_rows = max(1, int(control_rows))      # rows per control sample (the reference's rate)
        self.ref_tail: dict[str, np.ndarray] = {}           # the last control_rows references of each joint
        self.hold = {"n": 0, "cp": 0.0, "ls": 0.0}
        self.fault_start = fault_start
        self.after = {c: {"err_max": -math.inf, "err_sq": 0.0, "n": 0} for c in self.track}
        self.energy_at_fault: tuple[float, float] | None = None      # cp and ls supply energy then [J]
        self.energy_last = (math.nan, math.nan)
        self.fault_names = tuple(fault_names) if fault_names else None
        self.fault_target = fault_target
        self.fault_targets = tuple(fault_targets) if fault_targets else ()
        self.mon = {c: {"alarm_s": math.nan, "code": 0, "isolated_s": math.nan, "stop_s": math.nan,
                        "q_stop": math.nan, "drift": 0.0, "rmax": 0.0, "last_stop": 0.0}
                    for c in self.track if self.fault_names and f"ctrl.{c}.fault_alarm" in self.ix}
        cyl, _, part = (fault_target or "").partition(".")
        self.cmd_col = self.ix.get(f"{cyl}.u_{part}_V") if part[:1] == "v" else None
        self.commanded_s = math.nan if self.cmd_col is not None else None

    def update(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        ix = self.ix
        self.rows += len(rows)
        self.last_time = float(rows[-1, 0])
        after = None
        if self.fault_start is not None:
            # rows are at whole steps: a time within half a microsecond of the start is the start's row
            after = rows[:, 0] >= self.fault_start - 5e-7
            energy = (rows[:, ix["energy.supply_cp_J"]], rows[:, ix["energy.supply_ls_J"]])
            if self.energy_at_fault is None and np.any(after):
                k = int(np.argmax(after))
                self.energy_at_fault = (float(energy[0][k]), float(energy[1][k]))
            self.energy_last = (float(energy[0][-1]), float(energy[1][-1]))
        for c in self.cylinders:
            j = self.joint[c]
            q = rows[:, ix[f"{c}.q_rad"]]
            x = rows[:, ix[f"{c}.x_m"]]
            j["q_min"] = _nan_min(j["q_min"], np.min(q))
            j["q_max"] = _nan_max(j["q_max"], np.max(q))
            j["ph_max"] = _nan_max(j["ph_max"], np.max(rows[:, ix[f"{c}.p_head_Pa"]]))
            j["pr_max"] = _nan_max(j["pr_max"], np.max(rows[:, ix[f"{c}.p_rod_Pa"]]))
            j["at_stop"] += int(np.count_nonzero((x < 0.0) | (x > self.strokes[c])))
        self._monitor(rows, after)
        at_rest = None
        for c, tr in self.track.items():
            ref = rows[:, ix[f"ctrl.{c}.q_ref_rad"]]
            if np.all(np.isnan(ref)):                 # a passive joint (no reference): no tracking metrics
                continue
            tr["any_ref"] = True
            # at rest: the reference equals its value one control period earlier (the first rows compare
            # with the run's first reference: a run starts at rest)
            tail = self.ref_tail.get(c, np.full(self.control_rows, ref[0]))
            both = np.concatenate([tail, ref])
            rest = both[self.control_rows:] == both[:-self.control_rows]
            self.ref_tail[c] = both[-self.control_rows:]
            at_rest = rest if at_rest is None else (at_rest & rest)
            err = rows[:, ix[f"{c}.q_rad"]] - ref
            tr["err_max"] = _nan_max(tr["err_max"], np.max(np.abs(err)))
            tr["err_sq"] += float(np.sum(err ** 2))
            tr["n"] += len(err)
            if after is not None and np.any(after):
                af = self.after[c]
                af["err_max"] = _nan_max(af["err_max"], np.max(np.abs(err[after])))
                af["err_sq"] += float(np.sum(err[after] ** 2))
                af["n"] += int(np.count_nonzero(after))
            if f"ctrl.{c}.mode" not in ix or self.mode_names is None:
                continue
            mode = rows[:, ix[f"ctrl.{c}.mode"]].astype(int)
            draw = (rows[:, ix["supply.p_Pa"]] - self.p_tank) * (rows[:, ix[f"{c}.q_v2_m3_s"]]
                                                                  + rows[:, ix[f"{c}.q_v4_m3_s"]])
            for k in np.unique(mode):
                sel = mode == k
                tr["modes"][int(k)] = tr["modes"].get(int(k), 0) + int(np.count_nonzero(sel))
                tr["draw"][int(k)] = tr["draw"].get(int(k), 0.0) + float(np.sum(draw[sel]))
            prev = mode[0] if tr["last_mode"] is None else tr["last_mode"]
            switched = np.diff(np.concatenate([[prev], mode])) != 0
            # segments: a new one at each start of a move (rest -> moving)
            moving = ~rest
            starts = moving & ~np.concatenate([[tr["was_moving"]], moving[:-1]])
            seg = len(tr["per_segment"]) - 1 + np.cumsum(starts)
            per = np.zeros(int(seg[-1]) + 1, dtype=np.int64)
            per[:len(tr["per_segment"])] = tr["per_segment"]
            np.add.at(per, seg[switched], 1)
            tr["per_segment"] = per
            tr["was_moving"] = bool(moving[-1])
            tr["last_mode"] = int(mode[-1])
        if at_rest is not None and np.any(at_rest):
            h = self.hold
            h["n"] += int(np.count_nonzero(at_rest))
            h["cp"] += float(np.sum(rows[at_rest, ix["supply.power_cp_W"]]))
            h["ls"] += float(np.sum(rows[at_rest, ix["supply.power_ls_W"]]))

    def _monitor(self, rows: np.ndarray, after) -> None:
        ix, t = self.ix, rows[:, 0]
        if self.cmd_col is not None and math.isnan(self.commanded_s) and after is not None:
            hit = np.flatnonzero(after & (rows[:, self.cmd_col] > 0.0))
            if len(hit):
                self.commanded_s = float(t[hit[0]])
        for c, m in self.mon.items():
            alarm = rows[:, ix[f"ctrl.{c}.fault_alarm"]]
            code = rows[:, ix[f"ctrl.{c}.fault_isolated"]]
            stop = rows[:, ix[f"ctrl.{c}.fault_stop"]]
            q = rows[:, ix[f"{c}.q_rad"]]
            res = np.abs(np.concatenate([rows[:, ix[f"ctrl.{c}.residual_head"]], rows[:, ix[f"ctrl.{c}.residual_rod"]]]))
            m["rmax"] = _nan_max(m["rmax"], float(np.nanmax(res)) if np.any(np.isfinite(res)) else 0.0)
            if math.isnan(m["alarm_s"]):
                k = np.flatnonzero(alarm > 0.0)
                if len(k):
                    m["alarm_s"] = float(t[k[0]])
            named = np.flatnonzero((code > 0.0) & (code < len(self.fault_names) - 1))     # not "unisolated"
            if math.isnan(m["isolated_s"]) and len(named):
                m["isolated_s"] = float(t[named[0]])
            if np.any(code > 0.0):
                m["code"] = int(code[np.flatnonzero(code > 0.0)[-1]])
            # each stop's drift from where it began (control may resume and stop again elsewhere)
            prev = np.concatenate([[m["last_stop"]], stop[:-1]])
            for k in np.flatnonzero((stop > 0.0) & (prev <= 0.0)):
                if math.isnan(m["stop_s"]):
                    m["stop_s"] = float(t[k])
                m["q_stop"] = float(q[k])
                end = np.flatnonzero(stop[k:] <= 0.0)
                seg = q[k:k + (end[0] if len(end) else len(q) - k)]
                m["drift"] = _nan_max(m["drift"], float(np.max(np.abs(seg - m["q_stop"]))))
            if stop[0] > 0.0 and m["last_stop"] > 0.0:       # a stop carried over from the last chunk
                end = np.flatnonzero(stop <= 0.0)
                seg = q[:end[0] if len(end) else len(q)]
                m["drift"] = _nan_max(m["drift"], float(np.max(np.abs(seg - m["q_stop"]))))
            m["last_stop"] = float(stop[-1])

    def monitor(self, summary: dict) -> None:
        """summary["monitor"] for a controller with a fault monitor: per joint what it raised and named, and
        for the run: the first alarm, whether it came before any fault (a false alarm), the delay from the
        fault (a cartridge's: from its first command after the fault started) and whether the component
        named is the faulty one."""
        if not self.mon:
            return
        out: dict = {}
        first = (math.inf, None)
        for c, m in self.mon.items():
            if not self.track[c]["any_ref"]:           # passive: nothing monitored
                continue
            out[c] = {"alarm_s": m["alarm_s"], "isolated": self.fault_names[m["code"]],
                      "isolated_s": m["isolated_s"], "stop_s": m["stop_s"],
                      "stop_drift_rad": m["drift"] if not math.isnan(m["stop_s"]) else math.nan,
                      "max_residual": m["rmax"]}
            if m["alarm_s"] < first[0]:
                first = (m["alarm_s"], c)
        t_alarm, joint = first
        start = self.fault_start
        out["alarm"] = 0 if joint is None else 1
        out["false_alarm"] = int(joint is not None and (start is None or t_alarm < start - 5e-7))
        onset = start if start is not None else math.nan
        if self.commanded_s is not None:
            onset = self.commanded_s                # NaN: never commanded after the fault began
        out["fault_commanded_s"] = onset
        out["detection_delay_s"] = (t_alarm - onset) if (joint is not None and start is not None) else math.nan
        correct = math.nan
        if start is not None and self.fault_target and self.fault_targets:
            cyl, _, part = self.fault_target.partition(".")
            named = [(c, self.fault_targets[self.mon[c]["code"]]) for c in self.mon]
            if cyl == "supply":                     # the pump, its relief or its transducer: "supply"
                correct = float(any(what == "supply" for _, what in named))
            else:
                correct = float(any(c == cyl and what == part for c, what in named))
        out["isolated_correctly"] = correct
        summary["monitor"] = out

    def joint_summary(self, c: str) -> dict:
        """q_min_rad, q_max_rad, end_stop_time_s, p_head_max_Pa, p_rod_max_Pa (NaN without rows)."""
        j = self.joint[c]
        none = self.rows == 0
        return {"q_min_rad": math.nan if none else j["q_min"], "q_max_rad": math.nan if none else j["q_max"],
                "end_stop_time_s": j["at_stop"] * self.row_dt,
                "p_head_max_Pa": math.nan if none else j["ph_max"], "p_rod_max_Pa": math.nan if none else j["pr_max"]}

    def tracking(self, summary: dict) -> None:
        """Add the tracking and mode metrics to summary["joints"], and energy.per_mode_cp_J."""
        per_mode: dict[str, float] = {}
        for c, tr in self.track.items():
            if not tr["any_ref"] or tr["n"] == 0:
                continue
            out = summary["joints"][c]
            out["max_abs_error_rad"] = tr["err_max"]
            out["rms_error_rad"] = math.sqrt(tr["err_sq"] / tr["n"])
            af = self.after[c]
            if af["n"]:
                out["max_abs_error_after_fault_rad"] = af["err_max"]
                out["rms_error_after_fault_rad"] = math.sqrt(af["err_sq"] / af["n"])
            if not tr["modes"]:
                continue
            out["time_in_mode_s"], out["supply_cp_by_mode_J"] = {}, {}
            for k in sorted(tr["modes"]):
                name = self.mode_names[k] if 0 <= k < len(self.mode_names) else str(k)
                out["time_in_mode_s"][name] = tr["modes"][k] * self.row_dt
                out["supply_cp_by_mode_J"][name] = tr["draw"][k] * self.row_dt
                per_mode[name] = per_mode.get(name, 0.0) + out["supply_cp_by_mode_J"][name]
            out["mode_switches"] = int(np.sum(tr["per_segment"]))
            out["mode_switches_per_segment_max"] = int(np.max(tr["per_segment"]))
        if per_mode:
            summary["energy"]["per_mode_cp_J"] = per_mode
        if self.energy_at_fault is not None:
            summary["energy"]["supply_cp_after_fault_J"] = self.energy_last[0] - self.energy_at_fault[0]
            summary["energy"]["supply_ls_after_fault_J"] = self.energy_last[1] - self.energy_at_fault[1]
        if self.hold["n"]:
            n = self.hold["n"]
            summary["hold"] = {"time_s": n * self.row_dt, "supply_cp_W": self.hold["cp"] / n,
                               "supply_ls_W": self.hold["ls"] / n}
