"""Lockstep runs: the distributed system (`dqpid run`) vs the in-process run of the same work.

Distributed: `run_and_summarise` on the scenario (logger, replay with its segment log, plant and
agent as processes over Zenoh); its summary's `wall_time_s` is the run phase, from the start
command to the agents' "done", and `startup_s` the time until every service was ready (reported
apart: it is process start-up, not per-step cost). A `PeakRssSampler` reads every service
child's VmHWM meanwhile. In-process: the same scenario and seed in one process, recorded to
run.mcap as `dqpid sim --record` does (`record_inprocess`): the distributed run's logger writes
that file too, so this is the same work and `ratio` compares with it. The run without a
recording (`run_inprocess`, plain `dqpid sim`) is measured beside it (`ratio_unrecorded`). Each
`wall_time_s` covers the same steps. Each variant runs `repeats` times; the fastest run of each
is reported (the machine is shared, so the minimum is the best estimate of the cost), every
run is listed too. All should learn the same thing: `results_agree` says whether their RMSE
does. The sampler follows the supervisor's `<out>/pids.json`.
"""

from __future__ import annotations

import math
import shutil
import signal
from pathlib import Path
from typing import Any

from dqpid.bench.procs import BenchError, PeakRssSampler
from dqpid.bench.stats import ratio
from dqpid.inprocess import run_inprocess
from dqpid.inprocess_recording import record_inprocess
from dqpid.recording import RECORDING_FILE
from dqpid.schemas.scenario import Scenario, load_scenario, with_overrides
from dqpid.services.supervisor.summary import run_and_summarise


def scenario_for(path: Path, steps: int | None) -> Scenario:
    scenario = load_scenario(path)
    return with_overrides(scenario, steps=steps) if steps is not None else scenario


def _rmse(summary: dict[str, Any]) -> list[float]:
    rmse = summary["metrics"]["rmse"]
    return [float(rmse["v_x"]), float(rmse["w_z"])]


def run_distributed(scenario: Scenario, out: Path) -> tuple[dict[str, Any], dict[str, float]]:
    """(summary, peak RSS in MiB per service kind) of one distributed run."""
    shutil.rmtree(out, ignore_errors=True)
    # The supervisor installs its own SIGINT/SIGTERM handlers; the bench's come back after.
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with PeakRssSampler(out / "pids.json") as sampler:
            code, summary = run_and_summarise(scenario, out, progress=False)
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    if code != 0 or summary.get("failed"):
        raise BenchError(f"the distributed run failed (exit {code}): {summary.get('failed')}")
    return summary, dict(sampler.peaks)


def bench_husky(path: Path, steps: int | None, repeats: int,
                workdir: Path) -> tuple[dict[str, Any], dict[str, float]]:
    """husky_lockstep figures and the services' peak RSS."""
    scenario = scenario_for(path, steps)
    plain = [run_inprocess(scenario).summary for _ in range(repeats)]
    inproc = [record_inprocess(scenario, _fresh(workdir / f"sim-run{i}") / RECORDING_FILE).summary
              for i in range(repeats)]
    dist: list[dict[str, Any]] = []
    rss: dict[str, float] = {}
    for i in range(repeats):
        summary, peaks = run_distributed(scenario, workdir / f"husky-run{i}")
        dist.append(summary)
        rss = {k: max(v, rss.get(k, 0.0)) for k, v in peaks.items()}
    best_d, best_i, best_p = (min(runs, key=lambda s: float(s["wall_time_s"]))
                              for runs in (dist, inproc, plain))
    sim_s = float(best_i["sim_time_s"])
    d_wall, i_wall = float(best_d["wall_time_s"]), float(best_i["wall_time_s"])
    p_wall = float(best_p["wall_time_s"])
    same = all(math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
               for other in (best_i, best_p)
               for a, b in zip(_rmse(best_d), _rmse(other), strict=True))
    result = {
        "results_agree": same, "rmse_distributed": _rmse(best_d), "rmse_inprocess": _rmse(best_i),
        "steps": scenario.steps, "sim_time_s": sim_s,
        "distributed_wall_s": d_wall, "inprocess_wall_s": i_wall,
        "ratio": ratio(d_wall, i_wall),
        "inprocess_unrecorded_wall_s": p_wall, "ratio_unrecorded": ratio(d_wall, p_wall),
        "overhead_ms_per_step": (d_wall - i_wall) / scenario.steps * 1e3,
        "sim_speed_x": ratio(sim_s, d_wall), "inprocess_sim_speed_x": ratio(sim_s, i_wall),
        "inprocess_unrecorded_sim_speed_x": ratio(sim_s, p_wall),
        "startup_s": float(best_d["startup_s"]),
        "distributed_runs_wall_s": [float(s["wall_time_s"]) for s in dist],
        "inprocess_runs_wall_s": [float(s["wall_time_s"]) for s in inproc],
        "inprocess_unrecorded_runs_wall_s": [float(s["wall_time_s"]) for s in plain],
        "startup_runs_s": [float(s["startup_s"]) for s in dist],
    }
    return result, rss


def _fresh(folder: Path) -> Path:
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def bench_quadrotor(path: Path, steps: int | None, repeats: int) -> dict[str, Any]:
    scenario = scenario_for(path, steps)
    runs = [run_inprocess(scenario).summary for _ in range(repeats)]
    best = min(runs, key=lambda s: float(s["wall_time_s"]))
    wall, sim_s = float(best["wall_time_s"]), float(best["sim_time_s"])
    return {"steps": scenario.steps, "sim_time_s": sim_s, "inprocess_wall_s": wall,
            "sim_speed_x": ratio(sim_s, wall),
            "inprocess_runs_wall_s": [float(s["wall_time_s"]) for s in runs]}
