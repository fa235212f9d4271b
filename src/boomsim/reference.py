"""The scenario field reference, generated from the `param()` declarations (and the controllers' GAINS and
MODES tables), so that the documentation cannot drift from what the loader accepts.

    uv run python -m boomsim.reference > docs/reference/fields.md

`tests/test_docs.py` fails when the committed page differs from what this prints.
"""

from __future__ import annotations

import sys


def _field_rows(cls) -> list[str]:
    import dataclasses
    import typing

    from boomsim.params import describe_range

    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if "doc" not in meta:
            continue
        typ = hints[f.name]
        if typ is bool:
            allowed = "true or false"
        elif typ is str and not meta.get("choices"):
            allowed = "a string"
        elif typing.get_origin(typ) is tuple:
            allowed = f"{meta.get('length') or 'any number of'} numbers, each {describe_range(meta)[len('a number '):]}" \
                + (", increasing" if meta.get("increasing") else "")
        else:
            allowed = describe_range(meta) + (", a whole number" if typ is int else "")
        default = "required" if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING \
            else _value(f.default if f.default is not dataclasses.MISSING else f.default_factory())
        rows.append(f"| `{f.name}` | {meta.get('unit') or ''} | {allowed} | {default} | {meta.get('doc', '')} |")
    return rows


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, str):
        return f'"{v}"'
    return str(v)


HEADER = "| field | unit | allowed | default | meaning |\n|---|---|---|---|---|"


def _section(title: str, cls, note: str = "") -> str:
    body = "\n".join(_field_rows(cls))
    return f"## {title}\n\n" + (f"{note}\n\n" if note else "") + f"{HEADER}\n{body}\n"


def _controller_section(title: str, table: dict, note: str) -> str:
    rows = [f"| `{k}` | {unit} | [{lo:g}, {hi:g}] | {default:g} | {doc} |"
            for k, (_, unit, default, lo, hi, doc) in table.items()]
    return f"## {title}\n\n{note}\n\n{HEADER}\n" + "\n".join(rows) + "\n"


def _faults_section() -> str:
    from boomsim.faults import KINDS, NoParameters

    where = {"valve": "`<joint>.v1` .. `v5`", "spool": "`<joint>.spool`", "cylinder": "`<joint>.cylinder`",
             "sensor": "`<joint>.q`, `.p_head`, `.p_rod`, `supply.p`", "supply": "`supply`"}
    out = ["## [[faults]]\n\nWhat fails in the plant, and when: each entry a `kind`, a `target`, a `start` [s] "
           "inside the run, an optional `end` [s] (none: to the end) and the kind's fields below "
           "(`src/boomsim/faults.py` says what each does). One fault per target at a time. The controllers "
           "never see the list. A sweep axis reaches a field by its index: `faults.0.start`.\n",
           "| kind | targets | fields |\n|---|---|---|"]
    for kind, (classes, params) in KINDS.items():
        import dataclasses
        fields = ", ".join(f"`{f.name}`" for f in dataclasses.fields(params)) or "none"
        out.append(f"| `{kind}` | {'; '.join(where[c] for c in classes)} | {fields} |")
    seen = set()
    for kind, (_, params) in KINDS.items():
        if params is NoParameters or params in seen:
            continue
        seen.add(params)
        users = ", ".join(f"`{k}`" for k, (_, p) in KINDS.items() if p is params)
        out.append(f"\n### {users}\n\n{HEADER}\n" + "\n".join(_field_rows(params)))
    return "\n".join(out) + "\n"


def field_reference() -> str:
    """The whole page (Markdown)."""
    from boomsim.hydraulics.cylinder import Cylinder
    from boomsim.hydraulics.fluid import Fluid
    from boomsim.hydraulics.orifice import Orifice
    from boomsim.hydraulics.spool import FourWaySpool
    from boomsim.hydraulics.supply import Supply
    from boomsim.hydraulics.valve import CartridgeValve, Scatter
    from boomsim.scenario import ArmSetup, BenchSetup, LinkChange, RunSettings, Sensors
    from controllers.arc import GAINS, MODES

    parts = [
        "# Every scenario field\n\n"
        "Generated from the declarations in the code (`uv run python -m boomsim.reference`); a test fails when "
        "this page is stale. Units are SI, pressures absolute. A field outside its range is refused before "
        "anything runs, with one line naming it and the range. `--set key=value` reaches any of them by its "
        "dotted key, e.g. `--set hydraulics.fluid.bulk_modulus=7e8`.\n",
        _section("[run]", RunSettings),
        _section("[sensors]", Sensors),
        _section("[plant] (arm)", ArmSetup, "Also `model` (a folder of `assets/`, default `purdue_arm`), or "
                 "`urdf` and `hydraulics` (paths relative to the scenario file), `[plant.initial]` with `q` "
                 "(rad per joint) and `p_head` (`\"hold\"`, a number, or a table per joint), and `tip_force` "
                 "(points `{t, fx, fy, fz}` of a scripted force at the tip [s, N])."),
        _section("[plant.links.&lt;link&gt;] (arm: turret, boom, stick, payload_mount)", LinkChange,
                 "How a plant link differs from the nominal URDF, which the controllers keep."),
        _section("[hydraulics.fluid] / [bench.fluid]", Fluid),
        _section("[hydraulics.supply]", Supply),
        _section("[hydraulics.valves] (and [hydraulics.valves.v1] .. v5)", CartridgeValve,
                 "The programmable valve's five cartridges (paper Fig. 1): valve 1 head -> tank, 2 supply -> "
                 "head, 3 head <-> rod, 4 supply -> rod, 5 rod -> tank. `[hydraulics.valves]` sets all five, "
                 "`v1`..`v5` one."),
        _section("[hydraulics.scatter]", Scatter, "Cartridge-to-cartridge scatter, drawn from `run.seed` (normal, "
                 "truncated at 3 standard deviations)."),
        _section("[hydraulics.spool]", FourWaySpool, "The four-way spool valve the baselines drive in place of "
                 "the programmable valve. `hydraulics.valve_block` = \"auto\" (default: the block the controller "
                 "drives), \"programmable\" or \"four_way_spool\"."),
        _section("[hydraulics.cylinders.&lt;joint&gt;] / [bench.cylinder]", Cylinder),
        _section("[bench]", BenchSetup, "`kind = \"bench\"`: one cylinder pushing a 1-D mass, fed from an ideal "
                 "source through fixed orifices; it sets every parameter itself."),
        _section("[bench.orifices.v1] .. v5", Orifice, "An orifice not listed is closed."),
        _faults_section(),
        _controller_section("[control.pv-arc.gains] (also 4way-arc, pid; per joint: [control.pv-arc.gains.boom])",
                            GAINS, "The controllers' gains and adaptation rates (`controllers/arc.py`). Equation "
                            "numbers are the paper's."),
        _controller_section("[control.pv-arc.modes]", MODES, "The working-mode selector (paper sec. 3.1), the "
                            "off-side pressure set-point and the in-position hold."),
    ]
    return "\n".join(parts)


if __name__ == "__main__":
    sys.stdout.write(field_reference())
