"""What a benchmark hands to ``report`` and ``compare``: a :class:`Table` of its ``--json`` result, and its
headline figures (:func:`pick` from the flattened result)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Table:
    """A markdown table: column names, rows of cells, and a note printed under it (what is timed, the goal)."""

    columns: list[str]
    rows: list[list[str]]
    note: str = ""

    def markdown(self) -> str:
        lines = ["| " + " | ".join(self.columns) + " |", "|" + "---|" * len(self.columns)]
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        return "\n".join(lines) + (f"\n\n{self.note}" if self.note else "")


def cell(value: float | None, digits: int = 2) -> str:
    """A figure with ``digits`` decimals and thousands separators; "–" for a missing one."""
    return "–" if value is None else f"{value:,.{digits}f}"


def ratio(value: float | None) -> str:
    """A ratio as ``12.3×`` (two significant decimals under 10); "–" for a missing one."""
    if value is None:
        return "–"
    return f"{value:.2f}×" if abs(value) < 10 else f"{value:.1f}×"


def flatten(result: Any, prefix: str = "") -> Iterator[tuple[str, float]]:
    """Every number in a ``--json`` result, keyed by its dotted path (``armadillo.kinrig.ms_per_solve``)."""
    if isinstance(result, dict):
        for key, value in result.items():
            yield from flatten(value, f"{prefix}{key}.")
    elif isinstance(result, (int, float)) and not isinstance(result, bool):
        yield prefix.removesuffix("."), float(result)


def pick(result: Any, *endings: str) -> dict[str, float]:
    """The numbers whose dotted path is, or ends with, one of ``endings`` (in the result's order)."""
    return {
        path: value
        for path, value in flatten(result)
        if any(path == end or path.endswith("." + end) for end in endings)
    }
