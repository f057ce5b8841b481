"""`dqpid report` on real recordings: figures, metrics recomputed from the MCAP, damaged input."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from dqpid.analysis.from_recording import summary_from_recording
from dqpid.analysis.recording import read_run
from dqpid.analysis.report import build_report, load_report_data
from dqpid.cli import main
from dqpid.recording import McapRecorder, run_metadata_record
from dqpid.schemas.messages import Heartbeat, Lifecycle, PlantState, RunMetadata
from tests.analysis.recordings import raw_messages, record, scenario

FIGURES = ("tracking.png", "gains.png", "pose.png", "learning.png", "tables.png")
STOPS = (  # a restarted agent (rejects add up), a plant, a service whose detail is not JSON
    Lifecycle(service="agent", id="agent0", state="failed",
              detail=json.dumps({"exit_code": 1, "rejected": {"malformed": 2}, "counters": {}})),
    Lifecycle(service="agent", id="agent0", state="stopped", detail=json.dumps(
        {"exit_code": 0, "rejected": {"malformed": 3, "old_step": 1}, "counters": {"ck": 4}})),
    Lifecycle(service="plant", id="plant0", state="running", detail="not a stop"),
    Lifecycle(service="plant", id="plant0", state="stopped", detail=json.dumps(
        {"exit_code": 0, "rejected": {"non_finite": 5}, "counters": {}})),
    Lifecycle(service="replay", id="replay", state="stopped", detail="done"),
)
S = 1_000_000_000
# logger0 beats, stops beating at 103.5 s (hung), is restarted at 110 s and beats again from
# 140 s (its start-up is no silence); the replay beats once and nothing follows.
BEATS = (
    *(Heartbeat(service="logger", id="logger0", seq=i + 1, wall_t_ns=t, pid=7)
      for i, t in enumerate((100 * S, 101 * S, 102 * S + S // 2, 103 * S + S // 2))),
    *(Heartbeat(service="logger", id="logger0", seq=i + 1, wall_t_ns=t, pid=8)
      for i, t in enumerate((140 * S, 141 * S))),
    Heartbeat(service="replay", id="replay", seq=1, wall_t_ns=100 * S, pid=9),
)
RESTART = (Lifecycle(service="logger", id="logger0", state="starting", wall_t_ns=110 * S),)
# agent0 is killed with -9 (no stop reported) and restarted from its step-50 checkpoint.
AGENT_STARTS = (
    Lifecycle(service="agent", id="agent0", state="starting"),
    Lifecycle(service="agent", id="agent0", state="ready", detail="fresh"),
    Lifecycle(service="agent", id="agent0", state="starting"),
    Lifecycle(service="agent", id="agent0", state="ready", detail="resumed at step 50"),
    Lifecycle(service="agent", id="agent0", state="running", detail="link lost"),
    Lifecycle(service="agent", id="agent0", state="running",
              detail="back at step 60 from its step-50 checkpoint: 10 steps of learning lost"),
)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """A real 30-step Husky run recorded to run.mcap, and its in-process summary."""
    folder = tmp_path_factory.mktemp("run")
    result = record(folder / "run.mcap", scenario(steps=30),
                    lifecycles=AGENT_STARTS + STOPS + RESTART,
                    heartbeats=BEATS)
    return folder, result.summary


@pytest.fixture(scope="module")
def report(run: tuple[Path, dict[str, Any]]) -> Path:
    folder, _ = run
    assert main(["report", str(folder)]) == 0
    return folder / "report"


def _states(path: Path) -> list[dict[str, Any]]:
    return [m for topic, schema, m in raw_messages(path) if schema == "dqpid.PlantState"]


def test_report_writes_every_figure_metrics_and_page(report: Path) -> None:
    for name in FIGURES:
        data = (report / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
    page = (report / "report.html").read_text()
    for name in FIGURES:
        assert f"src='{name}'" in page
    for text in ("Mahalanobis", "always &lt;= sqrt(D) for D DOF", "[setpoint]", "git revision",
                 "schema version", "RMSE, last 25 %", "IAE", "settling time", "overshoot",
                 "dqpid/sim/plant/plant0/state"):
        assert text in page, text
    assert "incomplete" not in page  # a finished recording has nothing to warn about


def test_metrics_json_equals_numpy_on_the_recorded_messages(run: tuple[Path, Any],
                                                            report: Path) -> None:
    folder, _ = run
    metrics = json.loads((report / "metrics.json").read_text())
    states = sorted(_states(folder / "run.mcap"), key=lambda m: m["tick"])
    assert len(states) == 300
    ref = np.array([s["ref"] for s in states])
    for key, signal in (("metrics", "y_filt"), ("metrics_raw", "y_raw")):
        e = ref - np.array([s[signal] for s in states])
        m = metrics[key]
        for d, name in enumerate(("v_x", "w_z")):
            assert m["rmse"][name] == pytest.approx(np.sqrt(np.mean(e[:, d] ** 2)), rel=1e-12)
            assert m["rmse_final"][name] == pytest.approx(
                np.sqrt(np.mean(e[-75:, d] ** 2)), rel=1e-12)
            assert m["iae"][name] == pytest.approx(np.sum(np.abs(e[:, d])) * 0.1, rel=1e-12)
        assert m["mean_euclidean"] == pytest.approx(np.mean(np.hypot(e[:, 0], e[:, 1])))
    # Husky's set point is constant: one segment; v_x settles at the first tick after the last
    # one outside max(0.05 |ref|, 0.02) (tick k ends at (k + 1) * 0.1 s).
    e_v = ref[:, 0] - np.array([s["y_filt"][0] for s in states])
    last_out = np.flatnonzero(np.abs(e_v) >= max(0.05 * abs(ref[0, 0]), 0.02))[-1]
    assert metrics["metrics"]["settling_time_s"]["v_x"] == pytest.approx((last_out + 2) * 0.1)
    gains = np.array([s["gains"] for s in states])
    assert metrics["agent"]["final_gains"] == gains[-1].tolist()
    assert metrics["agent"]["gain_travel"] == pytest.approx((gains[-1] - gains[0]).tolist())
    # Per DOF: the whole learner first reaches a depth when the first of its DOFs does.
    per_dof = metrics["agent"]["depth_reached_s_per_dof"]
    assert set(per_dof) == {"v_x", "w_z"}
    for depth, t in metrics["agent"]["depth_reached_s"].items():
        assert t == min(times[depth] for times in per_dof.values() if depth in times)
    counts: dict[str, int] = {}
    for topic, _, _ in raw_messages(folder / "run.mcap"):
        counts[topic] = counts.get(topic, 0) + 1
    assert metrics["recording"]["messages_per_topic"] == counts


def test_rejects_are_aggregated_from_the_final_lifecycles(report: Path) -> None:
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["rejected"] == {"malformed": 5, "old_step": 1, "non_finite": 5}
    agent = metrics["services"]["agent/agent0"]
    assert (agent["state"], agent["exit_code"], agent["stops"]) == ("stopped", 0, 2)
    # What the recording alone says of its restart, though the killed process reported nothing
    assert agent["starts"] == 2 and agent["events"] == [
        "resumed at step 50", "back at step 60 from its step-50 checkpoint: 10 steps of "
        "learning lost"]
    assert "10 steps of learning lost" in (report / "report.html").read_text()
    assert agent["counters"] == {"ck": 4}
    assert metrics["services"]["replay/replay"]["detail"] == "done"
    assert metrics["recording"]["dropped"] == {}
    assert metrics["metrics"]["mahalanobis_original"] <= math.sqrt(2)


def test_heartbeat_figures_count_the_beats_and_the_longest_silence(run: tuple[Path, Any],
                                                                   report: Path) -> None:
    folder, _ = run
    recorded: dict[str, int] = {}
    for _, schema, m in raw_messages(folder / "run.mcap"):
        if schema == "dqpid.Heartbeat":
            recorded[f"{m['service']}/{m['id']}"] = recorded.get(f"{m['service']}/{m['id']}", 0) + 1
    services = json.loads((report / "metrics.json").read_text())["services"]
    assert {k: v["heartbeats"] for k, v in services.items() if "heartbeats" in v} == recorded
    logger, replay = services["logger/logger0"], services["replay/replay"]
    # 103.5 s (last beat) to 110 s (the restart), not 110 s to 140 s (start-up)
    assert logger["longest_silence_s"] == 6.5 and logger["stops"] == 0
    assert replay["longest_silence_s"] is None  # one beat, nothing after it


def test_report_metrics_equal_summary_and_in_process_summary(run: tuple[Path, Any],
                                                             report: Path) -> None:
    folder, inprocess = run
    recorded = summary_from_recording(folder / "run.mcap")
    metrics = json.loads((report / "metrics.json").read_text())
    for key in ("metrics", "metrics_raw"):
        _assert_close(recorded[key], inprocess[key], key)
        _assert_close(metrics[key], recorded[key], key)
    agent = {k: v for k, v in inprocess["agent"].items() if k != "refinements"}
    _assert_close(recorded["agent"], agent, "agent")


def _assert_close(a: Any, b: Any, where: str) -> None:
    if isinstance(b, dict):
        assert isinstance(a, dict) and set(a) == set(b), where
        for k in b:
            _assert_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, list):
        assert isinstance(a, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_close(x, y, f"{where}[{i}]")
    elif isinstance(b, float) and not math.isnan(b):
        assert a == pytest.approx(b, abs=1e-9), where
    else:
        assert a == b or (isinstance(a, float) and math.isnan(a)), where


def _chunk_spans(path: Path) -> list[tuple[int, int]]:
    """(start, end) file offsets of every chunk record."""
    spans = []
    with open(path, "rb") as f:
        start = f.tell()
        for item in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
            if isinstance(item, Chunk):
                spans.append((start, f.tell()))
            start = f.tell()
    return spans


def test_a_recording_cut_inside_its_first_chunk_says_so(
    run: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder, _ = run
    start, end = _chunk_spans(folder / "run.mcap")[0]
    (tmp_path / "run.mcap").write_bytes((folder / "run.mcap").read_bytes()[:(start + end) // 2])
    err = _cli_error(["report", str(tmp_path)], capsys)
    assert "no PlantState of 'plant0' in the readable part: the file is cut short" in err
    assert "decoded topics" not in err


def test_truncated_recording_reports_with_the_loss_stated(
    run: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder, _ = run
    data = (folder / "run.mcap").read_bytes()
    spans = _chunk_spans(folder / "run.mcap")
    start, end = spans[len(spans) // 2]
    cut = (start + end) // 2  # in the middle of a chunk: everything before it survives
    (tmp_path / "run.mcap").write_bytes(data[:cut])
    assert main(["report", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "rep")]) == 0
    out = capsys.readouterr().out
    assert f"{cut - start} bytes after the last intact record were lost" in out
    assert "of the scenario's 30 (as far as the recording attests" in out
    metrics = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert metrics["recording"]["complete"] is False
    assert metrics["recording"]["lost_bytes"] == cut - start
    kept = metrics["recording"]["steps_recorded"]
    assert 0 < kept < 30
    states = read_run(tmp_path / "run.mcap").of_type(PlantState)
    e = np.array([s.ref for s in states[: kept * 10]]) - np.array(
        [s.y_filt for s in states[: kept * 10]])
    assert metrics["metrics"]["rmse"]["w_z"] == pytest.approx(np.sqrt(np.mean(e[:, 1] ** 2)))
    assert "bytes after the last intact record were lost" in (
        tmp_path / "rep" / "report.html").read_text()


def test_multi_part_recording_reports_as_one(tmp_path: Path) -> None:
    sc = scenario(steps=12)
    record(tmp_path / "run.mcap", sc, chunk_size=4096, part_bytes=20_000, flush_every_step=True)
    assert (tmp_path / "run.part1.mcap").is_file()
    rep = build_report(tmp_path)
    assert len(rep.metrics["recording"]["parts"]) >= 2
    assert rep.metrics["recording"]["messages_per_topic"]["dqpid/sim/plant/plant0/state"] == 120
    assert rep.metrics["sim_time_s"] == pytest.approx(12.0)


def test_older_schema_version_reports(run: tuple[Path, Any], tmp_path: Path) -> None:
    """Fields added later are absent, a field since removed is present: still the same metrics."""
    folder, _ = run
    rec = read_run(folder / "run.mcap")
    meta = {k: v for k, v in run_metadata_record(rec.metadata).items() if k != "versions"}
    meta["schema_version"] = "0"
    with open(tmp_path / "run.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="", library="dqpid/0.0.1")
        w.add_metadata("dqpid.run", meta)
        channels: dict[tuple[str, str], int] = {}
        for i, (topic, schema, msg) in enumerate(raw_messages(folder / "run.mcap")):
            if schema == "dqpid.AgentStatus":
                msg = {k: v for k, v in msg.items() if k not in ("refinements", "t_ns")}
            elif schema == "dqpid.PlantState":
                msg = {k: v for k, v in msg.items() if k not in ("roll_rad", "pitch_rad")}
                msg = {**msg, "legacy_quality": 1.0}
            if (topic, schema) not in channels:
                sid = w.register_schema(schema, "jsonschema", b'{"type": "object"}')
                channels[topic, schema] = w.register_channel(topic, "json", sid)
            w.add_message(channels[topic, schema], log_time=i, data=json.dumps(msg).encode(),
                          publish_time=i)
        w.finish()
    old = build_report(tmp_path / "run.mcap")
    assert any("schema version 0" in w for w in old.warnings)
    _assert_close(old.metrics["metrics"], summary_from_recording(folder / "run.mcap")["metrics"],
                  "metrics")
    assert old.metrics["refinements"] == []  # not in that version's AgentStatus
    # Nor was the attitude in its PlantState: NaN, where the new recording has the plant's.
    assert np.all(np.isnan(load_report_data(read_run(tmp_path / "run.mcap")).arrays["pose"][:, 4:]))
    assert np.all(np.isfinite(load_report_data(rec).arrays["pose"][:, 4:]))


def _cli_error(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dqpid: ") and "Traceback" not in err
    return err


def test_not_an_mcap_exits_2_with_one_line_and_no_traceback(tmp_path: Path) -> None:
    (tmp_path / "run.mcap").write_text("scenario = 'husky'\n" * 50)
    proc = subprocess.run([sys.executable, "-m", "dqpid", "report", str(tmp_path)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "not an MCAP file" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_foreign_mcap_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="acme-logger/3")
        w.add_metadata("robot", {"name": "r2"})
        sid = w.register_schema("acme.Temperature", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/sensors/temp", "json", sid)
        for i in range(5):
            w.add_message(cid, log_time=i, data=b'{"celsius": 21.5}', publish_time=i)
        w.finish()
    assert "not a DQPID recording" in _cli_error(["report", str(path)], capsys)
    assert not (tmp_path / "report").exists()


def test_dqpid_metadata_but_unknown_schemas_or_no_plant_state_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    meta = RunMetadata(run_id="r1", scenario_toml="", seed=1)
    path = tmp_path / "unknown.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="dqpid/9.0")
        w.add_metadata("dqpid.run", run_metadata_record(meta))
        sid = w.register_schema("dqpid.PlantStateV9", "jsonschema", b"{}")
        cid = w.register_channel("dqpid/r1/plant/p/state9", "json", sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()
    err = _cli_error(["report", str(path)], capsys)
    assert "no PlantState" in err and "unknown schemas" in err
    empty = tmp_path / "empty" / "run.mcap"
    empty.parent.mkdir()
    with McapRecorder(empty, meta):
        pass
    assert "no PlantState" in _cli_error(["report", str(empty.parent)], capsys)


def test_sim_record_then_report_with_default_output(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    scenario_file = Path(__file__).resolve().parents[2] / "scenarios" / "husky.toml"
    out = tmp_path / "sim"
    assert main(["sim", str(scenario_file), "--steps", "3", "--record", "--quiet",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    shutil.rmtree(out / "report", ignore_errors=True)
    assert main(["report", str(out / "run.mcap")]) == 0
    assert "wrote" in capsys.readouterr().out
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    _assert_close(metrics["metrics"], summary["metrics"], "metrics")
    assert metrics["run"]["seed"] == 1234 and metrics["run"]["run_id"] == "sim"


def test_a_plant_the_recording_lacks_exits_2_naming_the_recorded_ones(
    run: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = run
    err = _cli_error(["report", str(path), "--plant", "plant7", "--out", str(tmp_path / "r")],
                     capsys)
    assert "no plant 'plant7' in this recording; plants recorded: plant0 (choose" in err
    assert "decoded topics" not in err
    err = _cli_error(["report", str(path), "--plant", "rover", "--out", str(tmp_path / "r")],
                     capsys)
    assert "'rover' is not a plant id" in err
    assert not (tmp_path / "r").exists()


def test_a_single_plant_report_names_its_pair_and_lists_no_fleet(report: Path) -> None:
    metrics = json.loads((report / "metrics.json").read_text())
    assert (metrics["plant_id"], metrics["agent_id"]) == ("plant0", "agent0")
    assert "plants" not in metrics
    page = (report / "report.html").read_text()
    assert "Tracking metrics (plant0)" in page and "Fleet (" not in page


def test_only_run_plan_ids_are_pairs() -> None:
    from dqpid.analysis.from_recording import agent_of, is_pair_plant

    assert [p for p in ("plant0", "plant12", "rover", "plant", "plantx", "plant-1")
            if is_pair_plant(p)] == ["plant0", "plant12"]
    assert agent_of("plant12") == "agent12"


def test_a_quadrotor_report_draws_its_altitude_and_attitude(tmp_path: Path) -> None:
    record(tmp_path / "run.mcap", scenario("quadrotor", steps=6))
    data = load_report_data(read_run(tmp_path / "run.mcap"))
    pose = data.arrays["pose"]
    assert pose.shape == (60, 6) and np.all(np.isfinite(pose))
    assert np.max(np.abs(pose[:, 2] - data.scenario.plant.hover_z_m)) < 0.1  # hovering
    assert np.max(np.abs(pose[:, 4:])) > 1e-4  # it tilts to follow v_x and to hold its lateral
    rep = build_report(tmp_path)
    assert (rep.out / "pose.png").stat().st_size > 0
