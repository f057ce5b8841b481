"""A network partition in realtime mode: the agent's host is cut off for several seconds.

Host A runs the router, the supervisor (logger, replay, plant) and a liveliness probe; host B
runs the agent (a Zenoh client of the router). Mid-run, host B's switch port goes down (its
packets are lost, nothing errors), then comes back. Proven, from the recording on host A:
- the plant kept its clock: a StepResult for every step and 10 PlantStates per step, also
  while the agent was unreachable;
- it marked the gap (Lifecycle "command gap", after the cut) and held scenario.safe_gains
  from then until the agent's next command, and marked the gap's end (after the heal). Each
  direction of a TCP link recovers at its own retransmission time, so the first commands after
  the heal may be followed by a short second gap (the plant's StepResults still queued on the
  other direction): any further gap must start after the heal, within RECOVERY_S, and hold the
  safe gains too;
- the agent noticed the silence, waited, reported its plant back ("back after ...", recorded
  once the link works again), dropped the decision the gap made stale, and continued: commands
  for steps after the gap and its final status at the last step are recorded;
- nothing crashed: every service and the agent exit 0, the supervisor summarises the run.
Two lengths: 4 s (below Zenoh's 10 s lease: the TCP links survive and the queued messages
arrive late) and 13 s (beyond it: Zenoh closes the sessions and the client reconnects).
Figures (durations, counts) are printed as FIGURES lines for docs/reliability.md.
"""

from __future__ import annotations

import json
import re
import time
from itertools import pairwise
from pathlib import Path

import pytest

from dqpid.analysis.recording import RunRecording
from dqpid.schemas.messages import AgentStatus, GainCommand, PlantState, StepResult
from dqpid.schemas.scenario import load_scenario
from tests.network.netns import HostNet
from tests.network.remote_run import (
    ROUTER_PORT,
    Site,
    lifecycle_details,
    wait_for_line,
    write_scenario,
)

pytestmark = [pytest.mark.integration, pytest.mark.netns, pytest.mark.slow,
              pytest.mark.timeout(200)]

TIME_SCALE = 4.0  # a learning step every 0.25 s of wall time
GAP_START = re.compile(r"command gap: .* at step (\d+); holding scenario\.safe_gains")
GAP_END = re.compile(r"command gap ended at step (\d+)")
RECOVERY_S = 10.0  # after the heal, by when the links' retransmissions have caught up


@pytest.mark.parametrize(("cut_s", "steps"), [(4.0, 70), (13.0, 110)], ids=["4s", "13s"])
def test_partition_plant_holds_agent_reconnects(net: HostNet, tmp_path: Path, cut_s: float,
                                                steps: int) -> None:
    a = net.add_host("a")
    net.add_host("b")
    scenario_path = write_scenario(tmp_path / "scenario.toml", a.endpoint(ROUTER_PORT),
                                   run_id="part", steps=steps, mode="realtime",
                                   time_scale=TIME_SCALE)
    site = Site(net, scenario_path, "part", tmp_path)
    wait_for_line(site.router(), "routing on")
    probe, probe_log = site.probe()
    wait_for_line(probe, "probe ready")
    site.supervisor()
    agent = site.agent("b", 0, "--announce-s", "1", "--replay-wait-s", "30")
    wait_for_line(agent, "controls plant0")
    time.sleep(3.0)  # about 12 learning steps with the agent in control
    cut_ns = time.time_ns()
    net.cut("b")
    time.sleep(cut_s)
    heal_ns = time.time_ns()
    net.heal("b")
    site.wait_supervisor(150)
    assert agent.wait(20) == 0, agent.log()
    summary = site.summary()
    assert summary["failed"] is None
    assert all(s["exit_code"] == 0 for s in summary["services"].values()), summary["services"]

    rec = site.recording()
    scenario = load_scenario(scenario_path)
    gap = check_plant_held(rec, list(scenario.safe_gains), cut_ns, heal_ns)
    agent_counts = check_agent_came_back(rec, steps, gap[1])
    print("FIGURES partition", json.dumps(figures(rec, probe_log, cut_ns, heal_ns, gap)
                                          | {"agent_counters": agent_counts}))


def check_plant_held(rec: RunRecording, safe: list[float], cut_ns: int,
                     heal_ns: int) -> tuple[int, int, int, int]:
    """The plant's gap markers, clock and held gains; the partition's gap as (first step, last
    step, marked ns, ended ns)."""
    marks = lifecycle_details(rec, "plant", "plant0")
    starts = [(m, int(g.group(1))) for m in marks if (g := GAP_START.search(m.detail))]
    ends = [(m, int(g.group(1))) for m in marks if (g := GAP_END.search(m.detail))]
    details = [m.detail for m in marks]
    assert starts and len(starts) == len(ends), details
    gaps = list(zip(starts, ends, strict=True))  # ((start mark, step), (end mark, step))
    (mark, first), (unmark, last) = gaps[0]
    assert cut_ns < mark.wall_t_ns < heal_ns < unmark.wall_t_ns, details
    for (_, (ended, _)), ((again, _), _) in pairwise(gaps):
        # a recovery gap: after the previous one ended, soon after the heal
        assert ended.wall_t_ns < again.wall_t_ns < heal_ns + RECOVERY_S * 1e9, details
    results = sorted(m.step for m in rec.of_type(StepResult))
    assert results == list(range(results[-1] + 1))  # never a step without its StepResult
    ticks = sorted(m.tick for m in rec.of_type(PlantState))
    # contiguous from 0; in realtime a tick is published as it happens, so the ticks of the step
    # running when the run stopped may be there without their StepResult
    assert ticks == list(range(len(ticks)))
    assert 10 * results[-1] <= len(ticks) <= 10 * (results[-1] + 1)
    for (_, a), (_, b) in gaps:
        held = [s for s in rec.of_type(PlantState) if 10 * a <= s.tick < 10 * b]
        assert held and all(list(s.gains) == safe for s in held), (a, b, details)
    return first, last, mark.wall_t_ns, unmark.wall_t_ns


def check_agent_came_back(rec: RunRecording, steps: int, gap_end: int) -> dict[str, int]:
    """The agent's recorded side of the partition; its final counters."""
    events = lifecycle_details(rec, "agent", "agent0")
    assert any(e.state == "running" and "plant0 back after" in e.detail for e in events), \
        [e.detail for e in events]
    final = json.loads(next(e.detail for e in events if e.state == "stopped"))
    counters: dict[str, int] = final["counters"]
    assert counters["links_lost"] >= 1 and counters["gap_dropped"] >= 1, counters
    after = [c.step for c in rec.of_type(GainCommand) if c.step >= gap_end]
    assert after and max(after) == steps - 1
    assert max(s.step for s in rec.of_type(AgentStatus)) == steps
    return counters


def figures(rec: RunRecording, probe_log: Path, cut_ns: int, heal_ns: int,
            gap: tuple[int, int, int, int]) -> dict[str, float | int | None]:
    first, last, marked_ns, ended_ns = gap
    in_cut = [m for m in rec.of_type(StepResult) if cut_ns <= m.wall_t_ns <= heal_ns]
    states = [m for m in rec.of_type(PlantState) if cut_ns <= m.wall_t_ns <= heal_ns]
    resumed = min(c.wall_t_ns for c in rec.of_type(GainCommand) if c.wall_t_ns > heal_ns)
    token = [json.loads(line) for line in probe_log.read_text().splitlines()]
    agent = [t for t in token if t["key"].endswith("agent/agent0")]
    lost = [t["wall_t_ns"] for t in agent if not t["alive"] and cut_ns <= t["wall_t_ns"] <= heal_ns]
    back = [t["wall_t_ns"] for t in agent if t["alive"] and lost and t["wall_t_ns"] > lost[0]]
    return {
        "partition_s": (heal_ns - cut_ns) / 1e9,
        "step_results_during_partition": len(in_cut),
        "plant_states_during_partition": len(states),
        "gap_marked_after_cut_s": (marked_ns - cut_ns) / 1e9,
        "gap_marked_steps": last - first,
        "gap_marked_s": (ended_ns - marked_ns) / 1e9,
        "first_command_after_heal_s": (resumed - heal_ns) / 1e9,
        "agent_token_lost_after_cut_s": (lost[0] - cut_ns) / 1e9 if lost else None,
        "agent_token_back_after_heal_s": (back[0] - heal_ns) / 1e9 if back else None,
    }
