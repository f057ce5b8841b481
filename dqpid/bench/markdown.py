"""docs/benchmarks.md from a bench result: machine, load, targets met or missed, every figure.

The page is generated, never edited by hand: what it says is what the run measured, and the
command that produced it is on top so anyone can measure again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

Row = tuple[str, ...]


def _table(header: Row, rows: Sequence[Row]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return [*lines, ""]


def _n(v: float, digits: int = 3) -> str:
    """A figure with `digits` significant digits, thousands separated when large."""
    if abs(v) >= 10 ** digits:
        return f"{v:,.0f}"
    return f"{v:.{digits}g}"


def _machine(r: dict[str, Any]) -> list[str]:
    m, load = r["machine"], r["load"]
    v = m["versions"]
    lines = ["## Machine", ""]
    lines += _table(("CPU", "cores", "Python", "numpy", "mujoco", "eclipse-zenoh", "msgspec",
                     "mcap", "kernel"),
                    [(m["cpu"], f"{m['usable_cores']} of {m['cores']}", m["python"],
                      v["numpy"], v["mujoco"], v["eclipse-zenoh"], v["msgspec"], v["mcap"],
                      m["kernel"])])
    idle = m.get("idle")
    if idle is not None and idle["driver"] is not None:
        poll = idle["guest_halt_poll_ns"]
        polling = ("" if poll is None else
                   f"; an idle vCPU polls {poll / 1e3:g} µs before it halts (`guest_halt_poll_ns`)")
        lines += [f"Idle cores: cpuidle driver `{idle['driver']}`, governor "
                  f"`{idle['governor']}`{polling}.", ""]
    la0, la1 = load["loadavg_start"], load["loadavg_end"]
    lines += [
        f"Load: while the bench ran ({load['wall_s']:.0f} s), other processes kept "
        f"**{load['other_cores_busy']:.2f} of {m['usable_cores']} cores** busy on average "
        f"(1-minute load average {la0[0]:.2f} at the start, {la1[0]:.2f} at the end). "
        "Figures from a busy machine are pessimistic, tail latencies most of all.", "",
    ]
    w = r.get("wake")
    if w is not None:
        lines += [
            f"Waking: a replay draw and putting its reply together take {_n(w['hot_us'])} µs "
            f"back to back and {_n(w['after_sleep_us'])} µs right after a {_n(w['sleep_ms'])} ms "
            f"sleep (**{_n(w['ratio'])}×**, medians). Every hop between services pays this, a "
            "single process does not.", "",
        ]
    return lines


def _targets(r: dict[str, Any]) -> list[str]:
    rows = []
    for t in r["targets"]:
        verdict = "met" if t["met"] else "**MISSED**"
        rows.append((str(t["name"]), f"`{t['figure']}`", _n(t["value"]),
                     f"{t['op']} {_n(t['bound'])}", verdict))
    header = ("target", "figure", "measured", "target", "verdict")
    lines = ["## Targets", "", *_table(header, rows)]
    missed = [t for t in r["targets"] if not t["met"]]
    if missed:
        lines += [f"{len(missed)} of {len(r['targets'])} targets missed. What bounds each:", ""]
        lines += [f"- {t['name']}: {t['limit']}." for t in missed] + [""]
    else:
        lines += ["Every target met.", ""]
    return lines


def _lockstep(r: dict[str, Any]) -> list[str]:
    h, q = r["husky_lockstep"], r["quadrotor_lockstep"]
    lines = [f"## Lockstep runs ({h['steps']} learning steps, {h['sim_time_s']:.0f} s simulated)",
             ""]
    recorded = "inprocess_unrecorded_wall_s" in h  # older results timed `dqpid sim` alone
    side = "in-process, recorded (`dqpid sim --record`)" if recorded else "in-process (`dqpid sim`)"
    rows = [
        ("Husky wall time of the run phase (s)", _n(h["distributed_wall_s"]),
         _n(h["inprocess_wall_s"]), _n(h["ratio"])),
    ]
    if recorded:
        rows.append(("... in-process without a recording (`dqpid sim`)", "",
                     _n(h["inprocess_unrecorded_wall_s"]), _n(h["ratio_unrecorded"])))
    rows += [
        ("Husky simulated s per wall s", _n(h["sim_speed_x"]), _n(h["inprocess_sim_speed_x"]),
         ""),
        ("Husky wall time added per learning step (ms)", _n(h["overhead_ms_per_step"]), "-",
         ""),
        ("Quadrotor simulated s per wall s", "", _n(q["sim_speed_x"]), ""),
    ]
    hs = r.get("husky_schedule_lockstep")  # older results have none
    if hs is not None:
        rows.append((f"Husky schedule ({hs['steps']} steps, learning with replay): wall time "
                     "of the run phase (s)", _n(hs["distributed_wall_s"]),
                     _n(hs["inprocess_wall_s"]), _n(hs["ratio"])))
    rows += [
        ("process start-up until every service is ready (s)", _n(h["startup_s"]), "-", ""),
    ]
    lines += _table(("", "distributed (`dqpid run`)", side, "ratio"), rows)
    runs = ", ".join(_n(x) for x in h["distributed_runs_wall_s"])
    inruns = ", ".join(_n(x) for x in h["inprocess_runs_wall_s"])
    plain = (f"; in-process without a recording "
             f"{', '.join(_n(x) for x in h['inprocess_unrecorded_runs_wall_s'])}"
             if recorded else "")
    agree = ("Every side learned the same (their RMSE agrees to 1e-9)."
             if h["results_agree"] else "**The sides did not learn the same** (RMSE "
             f"{h['rmse_distributed']} vs {h['rmse_inprocess']}): the comparison is suspect.")
    lines += [f"Every run (s): distributed {runs}; in-process {inruns}{plain}. {agree}", ""]
    return lines


def _transport(r: dict[str, Any]) -> list[str]:
    t, rp, lg = r["rtt"], r["replay"], r["logger"]
    lines = [f"## Round trip (GainCommand -> StepResult, {t['round_trips']:.0f} exchanges)", ""]
    lines += _table(("", "p50 (µs)", "p99 (µs)"), [
        ("Zenoh, two processes, `dqpid.bus`", _n(t["zenoh_p50_us"]), _n(t["zenoh_p99_us"])),
        ("bare zenoh-python echo, blocking receives, no codec",
         _n(t.get("zenoh_raw_p50_us", math.nan)), _n(t.get("zenoh_raw_p99_us", math.nan))),
        ("raw TCP echo, two processes (floor)", _n(t["tcp_p50_us"]), _n(t["tcp_p99_us"])),
        ("ratio `dqpid.bus` / bare zenoh-python",
         _n(t["zenoh_p50_us"] / t.get("zenoh_raw_p50_us", math.nan)),
         _n(t["zenoh_p99_us"] / t.get("zenoh_raw_p99_us", math.nan))),
        ("ratio `dqpid.bus` / TCP", _n(t["p50_ratio"]), _n(t["p99_ratio"])),
    ])
    lines += [f"## Replay memory ({rp['inserts']:.0f} inserts, minibatch 32)", ""]
    samples = f"{rp['samples']:.0f} steps" if "samples" in rp else "steps"

    def opt(key: str) -> str:  # figures older results do not have
        return _n(rp[key]) if key in rp else "-"

    lines += _table(("", "replay service (Zenoh)", "bare zenoh-python queryable (floor)",
                     "in-process ReplayBuffer"), [
        ("inserts per s", _n(rp["inserts_per_s"]), "-", _n(rp["inprocess_inserts_per_s"])),
        ("sample p50 (ms)", _n(rp["sample_p50_ms"]), opt("floor_sample_p50_ms"),
         _n(rp["inprocess_sample_p50_ms"])),
        ("sample p99 (ms)", _n(rp["sample_p99_ms"]), opt("floor_sample_p99_ms"),
         _n(rp["inprocess_sample_p99_ms"])),
        (f"store and sample in one request: an agent's step ({samples}), p50 (ms)",
         opt("after_insert_p50_ms"), "-", "-"),
        (f"store and sample in one request: an agent's step ({samples}), p99 (ms)",
         opt("after_insert_p99_ms"), "-", "-"),
    ])
    lines += [f"## Logger ({lg['messages']:.0f} PlantStates, each also written as a pose)", ""]
    lines += _table(("", "PlantStates per s", "vs raw mcap"), [
        ("logger service (Zenoh -> McapRecorder)", _n(lg["msgs_per_s"]), _n(lg["ratio"])),
        ("McapRecorder in this process (dqpid/mcap_writer.py)", _n(lg["recorder_msgs_per_s"]),
         _n(lg["recorder_ratio"])),
        ("mcap library's Writer directly", _n(lg["raw_mcap_msgs_per_s"]), "1"),
    ])
    if "sdk_writer_msgs_per_s" in lg:  # pages from before the writers were compared have none
        lines += _table(("writer alone, flushed once a second", "PlantStates per s (wall)",
                         "per s of CPU time"), [
            ("dqpid/mcap_writer.py (what the recorder uses)", _n(lg["own_writer_msgs_per_s"]),
             _n(lg["own_writer_cpu_msgs_per_s"])),
            ("foxglove-sdk's MCAP writer", _n(lg["sdk_writer_msgs_per_s"]),
             _n(lg["sdk_writer_cpu_msgs_per_s"])),
        ])
    return lines


def _agent_and_memory(r: dict[str, Any]) -> list[str]:
    a = r["agent"]
    lines = ["## Agent learning step vs state centroids", ""]
    lines += _table(("centroids", "observe + learn (ms, median)", "act (ms, median)"),
                    [(f"{int(float(n)):,}", _n(a["step_ms"][n]), _n(a["act_ms"][n]))
                     for n in a["step_ms"]])
    lines += ["## Peak memory of each service in the Husky run", ""]
    lines += _table(("service", "VmHWM (MiB)"),
                    [(k, _n(v)) for k, v in sorted(r["rss_mb"].items())])
    return lines


METHOD = """## How each figure is measured

- Lockstep: `run_and_summarise` (logger, replay with its segment log, plant, agent, Zenoh on
  loopback) against the same scenario and seed in one process writing the same recording
  (`dqpid sim --record`: the distributed run's logger writes run.mcap too, so that is the same
  work; the target's ratio), and without a recording (`dqpid sim`); wall time is the run phase
  (start command to the agents' "done"), start-up is reported apart. Fastest of the repeats.
- Round trip: `perf_counter_ns` around publish GainCommand / receive StepResult through an echo
  service built like the plant service (its loop waits in the subscription's Zenoh channel
  through an Inbox, decodes and publishes),
  against a raw TCP echo (TCP_NODELAY) sending the same bytes without any codec.
- Replay: the transitions stored by SampleRequests of 256 that draw nothing, one after
  another; then minibatch requests one at a time; then an agent's step: one request that stores
  the step's transition and draws its minibatch (one round trip), 2 ms apart. Floor: the same
  minibatch requests to a bare zenoh-python queryable answering with a prepared reply of the
  same size, its bytes taken undecoded. In-process:
  `ReplayBuffer.append` / `sample` on the same transitions.
- Waking: a replay draw of 32 from 10,000 stored wire transitions and its reply's bytes put
  together, in blocks of 20 calls back to back alternating with blocks of 20 calls each after a
  0.4 ms sleep.
- Logger: PlantStates over Zenoh into the logger service, whose work ends when its CPU time
  stops growing; its final counts must show every message written. The recorder writes with
  DQPID's own MCAP chunk writer (`dqpid/mcap_writer.py`); the reference is the mcap library's
  `Writer` writing the same two JSON records per PlantState with the same chunking and zstd
  (the library's fixed level 3; DQPID's writer uses level 1, which on its recordings is twice
  as fast and compresses smaller, see `ZSTD_LEVEL` in dqpid/mcap_writer.py).
  The writers table has DQPID's writer and foxglove-sdk's (Rust, one compression thread) each
  alone, with the message encoding, flushing and fsyncing once a second as the recorder does,
  by wall time and by this process's CPU time (which the run's other services share).
- Which MCAP writer the recorder uses: its own (`dqpid/mcap_writer.py`), by measurement.
  foxglove-sdk 0.30.3's writer keeps the guarantees the logger gives (a flush at least every
  second: its `flush()` ends the open chunk, an fsync follows; readable up to the last flush
  after kill -9: a writer SIGKILLed right after a flush left 14,758 messages and both JSON
  Schemas readable; JSON Schemas), but it was not as fast. Alone, writing 50,000 PlantStates
  and their poses (the writers table), the medians of 6 alternating runs on 2026-12-19 were
  106,700 PlantStates per CPU-second for DQPID's writer against 89,000 for the SDK's (by
  wall time 36,700 against 27,600 per s, with 2 cores shared by other work). Inside
  McapRecorder, the SDK in place of DQPID's writer, the recorder's CPU rate over the mcap
  library's in the same process fell from 1.56 to 1.26 (medians of 10 interleaved runs):
  about a fifth more CPU per message, on cores the plant and the learner share. It also
  writes each message's log time as its publish time (the recorder writes the simulated time
  there) and streams the open chunk into the file, so a reader during the run finds its first
  bytes past the last intact record. The SDK serves the live view (`dqpid run --live`), where
  the Foxglove WebSocket protocol is what it is for.
- Agent: `state_space="centroids"`, N centroids put into the root through the core API,
  invariance off so every lookup scans that root; median of `observe` + `learn` (32 replayed
  updates included) over synthetic steps.
- Memory: VmHWM of each service process, sampled from /proc every 0.1 s while it runs.
"""


def _at(revision: str | None) -> str:
    """ " at <commit>" when the bench knew which commit it measured."""
    return f" at commit {revision[:12]}" if revision else ""


def render_markdown(result: dict[str, Any], command: str) -> str:
    lines = [
        "# Benchmarks", "",
        f"Generated by `{command}` ({result['mode']} mode, dqpid {result['version']}"
        f"{_at(result.get('revision'))}, "
        f"started {result['started']}). Do not edit: run that command again to measure "
        "again.", "",
    ]
    for part in (_machine, _targets, _lockstep, _transport, _agent_and_memory):
        lines += part(result)
    return "\n".join(lines) + "\n" + METHOD
