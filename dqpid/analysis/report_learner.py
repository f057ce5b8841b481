"""The report page's learner section: its gains (first, last, the autotune's and the no-harm
guard's incumbent where the run had them), what the guard did, the tree, its refinements.

Everything comes from the summary dictionary `report_metrics` builds from the recording alone
(the guard's counts and incumbent: the agent's last AgentStatus.no_harm), so the page says what
`dqpid run`'s console summary says, number for number.
"""

from __future__ import annotations

from collections.abc import Sequence
from html import escape
from typing import Any

from dqpid.analysis.metrics import gain_names, learner_names
from dqpid.analysis.report_cells import num, table
from dqpid.schemas.scenario import Scenario


def _gain_columns(summary: dict[str, Any]) -> list[tuple[str, list[float]]]:
    """(header, gains) of the gain table: the first and last step's, how far they moved, and
    the autotune's and the no-harm guard's incumbent where the run had them."""
    agent = summary.get("agent", {})
    columns = [("initial (first step)", agent.get("initial_gains", [])),
               ("final (last step)", agent.get("final_gains", [])),
               ("final − initial", agent.get("gain_travel", []))]
    if summary.get("autotune"):
        columns.append(("autotune (relay, ZN)", summary["autotune"]["gains"]))
    if (agent.get("no_harm") or {}).get("incumbent") is not None:
        columns.append(("incumbent (no-harm guard, at the end)", agent["no_harm"]["incumbent"]))
    return columns


def agent_table(summary: dict[str, Any], scenario: Scenario) -> str:
    """Gains at the start and the end, how far they moved (and the autotune's and the
    incumbent's), what the no-harm guard did, depth and tree size."""
    agent = summary.get("agent", {})
    names = gain_names(scenario.n_dof * (2 if scenario.agent.gain_form == "pi" else 3),
                       scenario.agent.gain_param, scenario.dofs)
    columns = _gain_columns(summary)
    rows = [[escape(n)] + [num(gains[i]) if i < len(gains) else "—" for _, gains in columns]
            for i, n in enumerate(names)
            if any(i < len(gains) for _, gains in columns)]
    html = (table(["gain", *(escape(h) for h, _ in columns)], rows)
            + guard_table(summary, scenario.dofs))
    facts = [["max depth", num(agent.get("max_depth"))], ["tables", num(agent.get("tables"))],
             ["centroids", num(agent.get("centroids"))],
             ["refinement events recorded", num(len(summary.get("refinements", [])))],
             ["mean reward, first quarter", num(agent.get("reward_first_quarter"))],
             ["mean reward, last quarter", num(agent.get("reward_last_quarter"))]]
    per_dof = agent.get("depth_reached_s_per_dof")
    if per_dof:  # each DOF's own tree: one DOF can refine long before the other
        depths = sorted({int(d) for times in per_dof.values() for d in times})
        facts += [[f"time to reach depth {d}, {' / '.join(per_dof)} [s]",
                   " / ".join(num(times.get(str(d))) for times in per_dof.values())]
                  for d in depths if d > 1]
    else:
        facts += [[f"time to reach depth {d} [s]", num(t)]
                  for d, t in agent.get("depth_reached_s", {}).items()]
    return html + table(["learner", "value"], facts) + refinement_table(summary)


GUARD_COUNTS = (  # AgentStatus.no_harm's counts, named as in summary.json's agent.no_harm
    ("reverts", "the learner's explored gains cost more: back to the incumbent"),
    ("promotions", "explored gains cost less: they became the incumbent"),
    ("restores", "new gains (promoted or backed off) measured costlier: dropped for those before"),
    ("changes", "plant changes seen: the same gains measured far costlier than before"),
)


def guard_table(summary: dict[str, Any], dofs: Sequence[str]) -> str:
    """What the no-harm guard did, per sub-learner, as the console summary counts it: one row
    per kind of event ("" when the run did not use the guard)."""
    guard = summary.get("agent", {}).get("no_harm")
    if not guard:
        return ""
    kinds = [(k, about) for k, about in GUARD_COUNTS if k in guard]
    learners = learner_names(max((len(guard[k]) for k, _ in kinds), default=0), dofs)
    rows = [[escape(k)] + [num(guard[k][i]) if i < len(guard[k]) else "—"
                           for i in range(len(learners))] + [escape(about)]
            for k, about in kinds]
    header = ["no-harm guard", *(f"learner of {escape(n)}" for n in learners), "what it counts"]
    return (table(header, rows) + "<p class='note'>Counts over the whole run, from the agent's "
            "last recorded status; the incumbent column of the gain table holds the gains it "
            "kept at the end (the best it measured).</p>")


def refinement_table(summary: dict[str, Any]) -> str:
    """Every recorded refinement event (the learner's new tables)."""
    events = summary.get("refinements", [])
    if not events:
        return "<p class='note'>No refinement events recorded.</p>"
    rows = [[num(e["step"]), num(e["t_s"], 1), escape(str(e.get("tunes", e["learner"]))),
             escape(e["kind"]),
             f"{e['parent']} → {e['child']}", num(e["depth"]),
             escape(", ".join(f"{c:.3f}" for c in e["centre"]))] for e in events]
    return table(["learning step", "t [s]", "learner of", "kind (zoom: finer; move: recentred)",
                   "table", "depth", "gain centre"], rows)
