"""The report page's cells and tables: numbers shown no finer than they mean, every recorded
string escaped (the page shows a recording's contents, it never runs them)."""

from __future__ import annotations

from html import escape
from typing import Any


def num(x: Any, digits: int = 4) -> str:
    """A number to `digits` decimals (or significant digits when tiny or huge); None: "—"."""
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e-3 or abs(x) >= 1e4 else f"{x:.{digits}f}"
    return escape(str(x))


def tuned_dofs(summary: dict[str, Any]) -> list[str]:
    """The tuned DOFs, in order: the keys of the summary's per-DOF metrics."""
    return list(summary["metrics"]["iae"])


def unit(units: list[str] | tuple[str, ...], dof: str) -> str:
    """The unit of a DOF from a (linear, angular) pair."""
    return units[0] if dof.startswith("v") else units[1]


def counts(by_key: dict[str, int]) -> str:
    """Counts by reason or channel: "none", or "reason: n, ..."."""
    return (escape(", ".join(f"{k}: {v}" for k, v in sorted(by_key.items())))
            if by_key else "none")


def table(header: list[str], rows: list[list[str]]) -> str:
    """An HTML table of cells already escaped; the first column left-aligned."""
    head = "".join(f"<th class='l'>{h}</th>" if i == 0 else f"<th>{h}</th>"
                   for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f"<td class='l'>{c}</td>" if i == 0 else f"<td>{c}</td>"
                                    for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"
