"""`dqpid bench`: every result key present and finite, targets judged, the page rendered.

No timing thresholds here: the figures are the bench's to report, not the tests' to assert.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from dqpid.bench.markdown import render_markdown
from dqpid.bench.procs import BenchError, peak_rss_mb, service_name
from dqpid.bench.runner import AGENT_SIZES, KEYS, check_keys, lookup
from dqpid.bench.stats import percentile, rate
from dqpid.bench.targets import TARGETS, check_targets
from dqpid.bench.wake import bench_wake

ROOT = Path(__file__).resolve().parents[2]


def synthetic_result() -> dict[str, Any]:
    """A complete result with round numbers (what the bench would produce, shape for shape)."""
    steps = {str(n): v for n, v in zip(AGENT_SIZES, (0.5, 0.5, 0.6, 1.5), strict=True)}
    return {
        "mode": "quick", "started": "2026-01-01T00:00:00+00:00", "version": "0.1.0",
        "husky_lockstep": {"steps": 40, "sim_time_s": 40.0, "distributed_wall_s": 0.5,
                           "inprocess_wall_s": 0.25, "ratio": 2.0, "sim_speed_x": 80.0,
                           "overhead_ms_per_step": 6.25,
                           "inprocess_sim_speed_x": 160.0, "startup_s": 1.0,
                           "distributed_runs_wall_s": [0.5], "inprocess_runs_wall_s": [0.25],
                           "startup_runs_s": [1.0], "results_agree": True,
                           "rmse_distributed": [0.1, 0.2], "rmse_inprocess": [0.1, 0.2],
                           "inprocess_unrecorded_wall_s": 0.2, "ratio_unrecorded": 2.5,
                           "inprocess_unrecorded_sim_speed_x": 200.0,
                           "inprocess_unrecorded_runs_wall_s": [0.2]},
        "quadrotor_lockstep": {"sim_speed_x": 300.0},
        "husky_schedule_lockstep": {"steps": 40, "sim_time_s": 40.0, "distributed_wall_s": 0.6,
                                    "inprocess_wall_s": 0.5, "ratio": 1.2, "sim_speed_x": 66.0,
                                    "startup_s": 1.0},
        "rtt": {"zenoh_p50_us": 100.0, "zenoh_p99_us": 300.0, "zenoh_raw_p50_us": 90.0,
                "zenoh_raw_p99_us": 250.0, "tcp_p50_us": 10.0,
                "tcp_p99_us": 200.0, "p50_ratio": 10.0, "p99_ratio": 1.5, "round_trips": 300.0},
        "replay": {"inserts_per_s": 60_000.0, "sample_p50_ms": 0.5, "sample_p99_ms": 2.0,
                   "inprocess_inserts_per_s": 1e7, "inprocess_sample_p50_ms": 0.02,
                   "inprocess_sample_p99_ms": 0.05, "inserts": 3000.0,
                   "floor_sample_p50_ms": 0.25, "floor_sample_p99_ms": 0.75,
                   "after_insert_p50_ms": 1.25, "after_insert_p99_ms": 2.5},
        "logger": {"msgs_per_s": 20_000.0, "raw_mcap_msgs_per_s": 40_000.0,
                   "recorder_msgs_per_s": 30_000.0, "ratio": 0.5, "recorder_ratio": 0.75,
                   "messages": 3000.0, "own_writer_msgs_per_s": 50_000.0,
                   "own_writer_cpu_msgs_per_s": 60_000.0, "sdk_writer_msgs_per_s": 45_000.0,
                   "sdk_writer_cpu_msgs_per_s": 55_000.0},
        "agent": {"step_ms": steps, "act_ms": dict(steps), "centroids_held": {}},
        "rss_mb": {"logger": 50.0, "replay": 45.0, "plant": 78.0, "agent": 54.0},
        "machine": {"cpu": "Test CPU", "cores": 2, "usable_cores": 2, "python": "CPython 3.11",
                    "kernel": "6", "versions": {"numpy": "2", "mujoco": "4", "eclipse-zenoh": "1",
                                                "msgspec": "0.2", "mcap": "1.6"},
                    "idle": {"driver": "haltpoll", "governor": "haltpoll",
                             "guest_halt_poll_ns": 200_000}},
        "load": {"wall_s": 30.0, "own_cpu_s": 20.0, "other_cores_busy": 0.5,
                 "loadavg_start": [1.0, 1.0, 1.0], "loadavg_end": [1.5, 1.0, 1.0]},
        "wake": {"hot_us": 40.0, "after_sleep_us": 100.0, "ratio": 2.5, "sleep_ms": 0.4},
    }


def test_targets_are_judged_from_the_figures() -> None:
    verdicts = {t["figure"]: t for t in check_targets(synthetic_result())}
    assert len(verdicts) == len(TARGETS) == 11
    ratio = verdicts["husky_lockstep.ratio"]
    assert ratio["value"] == 2.0 and not ratio["met"] and ratio["limit"]
    assert not verdicts["husky_schedule_lockstep.ratio"]["met"]  # 1.2 > 1.15
    assert not verdicts["husky_lockstep.sim_speed_x"]["met"]  # 80 < 150
    bus = verdicts["rtt.zenoh_p99_us / rtt.zenoh_raw_p99_us"]
    assert bus["value"] == 1.2 and not bus["met"]  # against the bare zenoh-python echo
    assert verdicts["replay.inserts_per_s"]["met"] and not verdicts["replay.sample_p99_ms"]["met"]
    floor = verdicts["replay.sample_p99_ms / replay.floor_sample_p99_ms"]
    assert math.isclose(floor["value"], 2.0 / 0.75) and not floor["met"]
    assert not verdicts["replay.after_insert_p99_ms"]["met"]  # 2.5 > 1
    assert verdicts["logger.msgs_per_s / logger.raw_mcap_msgs_per_s"]["value"] == 0.5
    assert verdicts["agent.step_ms.10000"]["met"]  # 0.6 <= 1
    growth = verdicts["agent.step_ms.100000 / agent.step_ms.1000"]
    assert growth["value"] == 3.0 and not growth["met"] and "limit" in growth
    assert "limit" not in verdicts["agent.step_ms.10000"]


def test_check_keys_names_what_is_missing_or_not_finite() -> None:
    result = synthetic_result()
    check_keys(result)  # complete: no error
    del result["rss_mb"]["plant"]
    result["rtt"]["tcp_p50_us"] = math.nan
    with pytest.raises(BenchError) as err:
        check_keys(result)
    assert "rss_mb.plant (missing)" in str(err.value)
    assert "rtt.tcp_p50_us = nan" in str(err.value)
    assert lookup(synthetic_result(), "agent.step_ms.100000") == 1.5


def test_markdown_page_has_machine_targets_and_every_section() -> None:
    result = synthetic_result()
    result["targets"] = check_targets(result)
    page = render_markdown(result, "dqpid bench --quick")
    assert page.startswith("# Benchmarks\n")
    assert "`dqpid bench --quick`" in page and "Test CPU" in page
    assert "at commit" not in page  # the synthetic result names no revision
    assert page.count("**MISSED**") == sum(not t["met"] for t in result["targets"]) == 9
    assert "9 of 11 targets missed" in page
    assert "Husky schedule (40 steps, learning with replay)" in page
    for heading in ("## Machine", "## Targets", "## Lockstep runs", "## Round trip",
                    "## Replay memory", "## Logger", "## Agent learning step",
                    "## Peak memory", "## How each figure is measured"):
        assert heading in page
    assert "| 100,000 | 1.5 | 1.5 |" in page
    assert "| foxglove-sdk's MCAP writer | 45,000 | 55,000 |" in page  # beside DQPID's own
    assert "| sample p99 (ms) | 2 | 0.75 | 0.05 |" in page  # the service beside its floor
    assert "store and sample in one request: an agent's step (steps), p50 (ms) | 1.25 |" in page
    assert "after a 0.4 ms sleep (**2.5×**" in page
    assert "driver `haltpoll`" in page and "polls 200 µs before it halts" in page
    assert "| Husky wall time of the run phase (s) | 0.5 | 0.25 | 2 |" in page
    assert "| ... in-process without a recording (`dqpid sim`) |  | 0.2 | 2.5 |" in page


def test_markdown_page_renders_results_without_the_newer_figures() -> None:
    result = synthetic_result()
    result["targets"] = check_targets(result)  # judged when it was measured
    del result["wake"], result["husky_schedule_lockstep"]
    for key in ("floor_sample_p50_ms", "floor_sample_p99_ms", "after_insert_p50_ms",
                "after_insert_p99_ms"):
        del result["replay"][key]
    for key in ("own_writer_msgs_per_s", "own_writer_cpu_msgs_per_s", "sdk_writer_msgs_per_s",
                "sdk_writer_cpu_msgs_per_s"):
        del result["logger"][key]
    page = render_markdown(result, "dqpid bench")
    assert "| sample p99 (ms) | 2 | - | 0.05 |" in page and "ms sleep (**" not in page
    assert "writer alone" not in page


def test_wake_bench_sleeps_before_every_woken_call_and_never_between_hot_ones(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dqpid.bench import wake

    events: list[str] = []
    real_sample = wake.ReplayStore.sample_encoded

    def sample(self: Any, *args: Any) -> Any:
        events.append("work")
        return real_sample(self, *args)

    monkeypatch.setattr(wake.ReplayStore, "sample_encoded", sample)
    monkeypatch.setattr(wake.time, "sleep", lambda s: events.append(f"sleep {s}"))
    w = bench_wake(2 * wake.BLOCK, stored=100)
    block = ["work"] * (wake.BLOCK + 1) + [f"sleep {wake.SLEEP_S}", "work"] * wake.BLOCK
    assert events == block * 2  # per round: warm-up + hot block, then sleep/work pairs
    assert w["hot_us"] > 0 and w["after_sleep_us"] > 0 and w["sleep_ms"] == 0.4


def test_percentiles_and_rates_by_hand() -> None:
    assert percentile([1.0, 2.0, 3.0, 4.0, 5.0], 50) == 3.0
    assert percentile([0.0, 10.0], 99) == pytest.approx(9.9)
    assert rate(300, 1.5) == 200.0
    with pytest.raises(BenchError):
        percentile([], 50)
    with pytest.raises(BenchError):
        rate(1, 0.0)


def test_proc_readers_see_this_process() -> None:
    import os

    mb = peak_rss_mb(os.getpid())
    assert mb is not None and mb > 1.0
    assert service_name(os.getpid()) is None  # pytest is not a dqpid service


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_quick_bench_writes_every_key_finite(tmp_path: Path) -> None:
    out, page = tmp_path / "bench.json", tmp_path / "bench.md"
    proc = subprocess.run(
        [sys.executable, "-m", "dqpid", "bench", "--quick", "--json", str(out), "--markdown",
         str(page), "--husky", str(ROOT / "scenarios/husky.toml"), "--husky-schedule",
         str(ROOT / "scenarios/husky-schedule.toml"), "--quadrotor",
         str(ROOT / "scenarios/quadrotor.toml"), "--workdir", str(tmp_path / "work")],
        capture_output=True, text=True, timeout=280, cwd=tmp_path, check=False,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    for key in KEYS:
        value = lookup(result, key)
        assert isinstance(value, int | float) and math.isfinite(value), (key, value)
    assert result["mode"] == "quick"
    extra = ("replay.floor_sample_p50_ms", "replay.floor_sample_p99_ms",
             "replay.after_insert_p50_ms", "replay.after_insert_p99_ms", "wake.ratio",
             "husky_lockstep.inprocess_unrecorded_wall_s", "husky_lockstep.ratio_unrecorded",
             "logger.own_writer_msgs_per_s", "logger.sdk_writer_cpu_msgs_per_s")
    for key in extra:  # figures beside the required keys, which the page shows
        value = lookup(result, key)
        assert isinstance(value, float) and math.isfinite(value) and value > 0, (key, value)
    assert {t["figure"] for t in result["targets"]} == {t.figure for t in TARGETS}
    assert all(isinstance(t["met"], bool) for t in result["targets"])
    assert result["machine"]["cores"] >= 1 and result["machine"]["versions"]["eclipse-zenoh"]
    assert page.read_text().startswith("# Benchmarks")
    assert len(result["revision"]) == 40 and f"at commit {result['revision'][:12]}" in (
        page.read_text())  # the checkout's commit, so a page says what it measured
    for target in TARGETS:  # every verdict is printed
        assert target.name in proc.stdout
