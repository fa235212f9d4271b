"""Declared layouts of flat float64 arrays: one list of (name, size, unit, meaning) per array.

A compiled kernel takes its parameters and state as flat arrays and reads them at integer offsets. Those
offsets are generated here from one declaration, in order, so that adding a field is one line and nothing
is counted by hand; the same declaration documents the array (`markdown`) and is what tests check against:

    STATE = Layout("S_", [("q0", 1, "rad", "the angle the run started at"),
                          ("filter", 2, "rad, rad/s", "velocity filter: value, rate")])
    globals().update(STATE.constants())    # S_Q0 = 0, S_FILTER = 1, S_FILTER_SIZE = 2, S_SIZE = 3

A name is upper-cased after the prefix. Numba reads module globals as compile-time constants, so kernels
index with them at no cost. Pure bookkeeping: no plant or controller knowledge (the controllers may use it).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Field:
    name: str
    offset: int
    size: int
    unit: str
    meaning: str


class Layout:
    """The offsets of a flat array's fields, in declaration order, starting at `start`."""

    def __init__(self, prefix: str, entries, start: int = 0):
        self.prefix = prefix
        self.fields: list[Field] = []
        at = start
        seen = set()
        for name, size, unit, meaning in entries:
            if name in seen or int(size) != size or size < 1:
                raise ValueError(f"layout {prefix}: field {name!r} repeated or of size {size!r}")
            seen.add(name)
            self.fields.append(Field(name, at, int(size), unit, meaning))
            at += int(size)
        self.size = at

    def __getitem__(self, name: str) -> int:
        for f in self.fields:
            if f.name == name:
                return f.offset
        raise KeyError(name)

    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def constants(self) -> dict[str, int]:
        """{prefix + NAME: offset} for every field, prefix + NAME + _SIZE for every field wider than one, and
        prefix + SIZE: the array's length."""
        out = {f"{self.prefix}{f.name.upper()}": f.offset for f in self.fields}
        out |= {f"{self.prefix}{f.name.upper()}_SIZE": f.size for f in self.fields if f.size > 1}
        out[f"{self.prefix}SIZE"] = self.size
        return out

    def markdown(self) -> str:
        """The layout as a table: offset, name, size, unit, meaning."""
        rows = ["| offset | name | size | unit | meaning |", "|---|---|---|---|---|"]
        rows += [f"| {f.offset} | `{self.prefix}{f.name.upper()}` | {f.size} | {f.unit} | {f.meaning} |"
                 for f in self.fields]
        return "\n".join(rows)


def document(title: str, intro: list[str], sections) -> str:
    """A markdown page of layouts: `# title`, the intro lines, then `## heading` and the table of each
    (heading, layout) in `sections`."""
    parts = [f"# {title}", "", *intro]
    for heading, layout in sections:
        parts += ["", f"## {heading}", "", layout.markdown()]
    return "\n".join(parts) + "\n"
