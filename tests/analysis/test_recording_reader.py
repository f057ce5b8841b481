"""Reading recordings: clear errors for foreign files, lenient decoding of older schema versions."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.writer import Writer

from dqpid import topics
from dqpid.analysis.recording import read_run
from dqpid.errors import RecordingError
from dqpid.recording import McapRecorder, part_path, run_metadata_record
from dqpid.schemas.examples import example_plant_state
from dqpid.schemas.messages import GainCommand, PlantState, RunMetadata, StepResult

RUN = "r1"
META = RunMetadata(run_id=RUN, scenario_toml="", seed=5)
STATE = topics.plant_state(RUN, "p1")


def raw_mcap(path: Path, metadata: dict[str, dict[str, str]],
             channels: list[tuple[str, str, list[bytes]]], library: str = "acme/2.0") -> None:
    """An MCAP written without the recorder, as another program or an older DQPID would."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library=library)
        for name, record in metadata.items():
            w.add_metadata(name, record)
        for topic, schema_name, messages in channels:
            schema = w.register_schema(schema_name, "jsonschema", b'{"type": "object"}')
            channel = w.register_channel(topic, "json", schema)
            for i, data in enumerate(messages):
                w.add_message(channel, log_time=i, data=data, publish_time=i)
        w.finish()


def test_missing_empty_and_non_mcap_files(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="not found"):
        read_run(tmp_path / "absent.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RecordingError, match="an empty file, not an MCAP recording"):
        read_run(tmp_path / "empty.mcap")
    (tmp_path / "notes.mcap").write_text("scenario = 'husky'\n" * 20)
    with pytest.raises(RecordingError, match=r"not an MCAP file \(it starts with text\)"):
        read_run(tmp_path / "notes.mcap")
    (tmp_path / "noise.mcap").write_bytes(bytes(range(256)))
    with pytest.raises(RecordingError, match="does not start with MCAP's magic bytes"):
        read_run(tmp_path / "noise.mcap")


def test_a_recording_cut_short_before_its_metadata_says_so(tmp_path: Path) -> None:
    whole = tmp_path / "run.mcap"
    with McapRecorder(whole, META) as rec:
        rec.write(STATE, example_plant_state())
    data = whole.read_bytes()
    for n in (4, 12):  # inside the magic; inside the header record
        cut = tmp_path / f"cut{n}.mcap"
        cut.write_bytes(data[:n])
        with pytest.raises(RecordingError, match="an MCAP file cut short"):
            read_run(cut)
    first = data.index(b"dqpid.run")  # the metadata record's name, after the header
    cut = tmp_path / "before-meta.mcap"
    cut.write_bytes(data[:first])
    with pytest.raises(RecordingError, match=r"cut short before its 'dqpid\.run' metadata"):
        read_run(cut)


def test_mcap_from_another_program_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    raw_mcap(path, {"robot": {"name": "x"}}, [("/tf", "foxglove.FrameTransform", [b"{}"])])
    with pytest.raises(RecordingError, match=r"not a DQPID recording.*\['robot'\]"):
        read_run(path)


def test_missing_channels_name_what_was_recorded(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, META) as rec:
        rec.write(STATE, example_plant_state())
    run = read_run(path)
    with pytest.raises(RecordingError, match=r"no channel 'dqpid/r1/agent/a1/gains'.*plant/p1"):
        run.messages(topics.agent_gains(RUN, "a1"))
    with pytest.raises(RecordingError, match="no GainCommand messages"):
        run.of_type(GainCommand)
    assert [type(m) for m in run.messages(STATE)] == [PlantState]


def test_older_schema_version_decodes_leniently(tmp_path: Path) -> None:
    path = tmp_path / "old.mcap"
    old_run = {k: v for k, v in run_metadata_record(META).items()
               if k not in ("versions", "wall_t_ns")}
    old_run["schema_version"] = "0"
    # No e_ticks/wall_t_ns (added later), plus a field this version no longer knows.
    old_step = {"type": "StepResult", "plant_id": "p1", "step": 2, "t_ns": 2_000_000_000,
                "y": [0.1, 0.2], "ref": [0.3, 0.5], "ref_step": [0.3, 0.5],
                "e_start": [0.2, 0.3], "legacy_score": 0.5}
    raw_mcap(path, {"dqpid.run": old_run},
             [(topics.plant_step(RUN, "p1"), "dqpid.StepResult", [json.dumps(old_step).encode()])],
             library="dqpid/0.0.1")
    run = read_run(path)
    assert run.metadata.schema_version == 0 and run.metadata.versions == {}
    (step,) = run.of_type(StepResult)
    assert (step.step, step.y, step.e_ticks, step.wall_t_ns) == (2, (0.1, 0.2), (), 0)
    assert run.complete and run.recorder_counts == {}


def test_unknown_schemas_and_undecodable_messages_are_reported(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    good = json.dumps({"type": "Heartbeat", "service": "agent", "id": "a1", "seq": 1}).encode()
    bad = json.dumps({"type": "Heartbeat", "service": "agent"}).encode()  # fields missing
    hb = topics.heartbeat(RUN, "agent", "a1")
    raw_mcap(path, {"dqpid.run": run_metadata_record(META)},
             [(hb, "dqpid.Heartbeat", [good, bad, good]),
              ("dqpid/r1/acme", "acme.Thing", [b"{}"])])
    run = read_run(path)
    assert run.counts == {hb: 2}
    assert run.undecodable == {hb: 1}
    assert run.unknown_topics == ("dqpid/r1/acme",)


def test_parts_of_different_runs_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, META) as rec:
        rec.write(STATE, example_plant_state())
    with McapRecorder(part_path(path, 1), RunMetadata(run_id="r2", scenario_toml="", seed=5)):
        pass
    with pytest.raises(RecordingError, match=r"different runs \['r1', 'r2'\]"):
        read_run(path)


def test_parts_are_read_until_the_first_gap(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    for index, tick in ((0, 0), (2, 2)):  # no part 1
        with McapRecorder(part_path(path, index), META) as rec:
            rec.write(STATE, example_plant_state(tick))
    run = read_run(path)
    assert run.parts == (path,)
    assert [m.tick for m in run.of_type(PlantState)] == [0]


def test_a_newest_part_with_nothing_readable_yet_is_left_out_as_lost(tmp_path: Path) -> None:
    """A logger restarted a moment ago has opened its part but written nothing readable."""
    path = tmp_path / "run.mcap"
    with McapRecorder(path, META) as rec:
        rec.write(STATE, example_plant_state(0))
    header = part_path(path, 1)
    for content in (b"", b"\x89MCAP0\r\n"):  # just opened; the magic and nothing after it
        header.write_bytes(content)
        run = read_run(path)
        assert run.parts == (path,) and not run.complete
        assert run.lost_bytes == len(content)
        assert [m.tick for m in run.of_type(PlantState)] == [0]
    # Not the newest part: a damaged part in the middle is an error, not a loss to skip over.
    with McapRecorder(part_path(path, 2), META) as rec:
        rec.write(STATE, example_plant_state(2))
    with pytest.raises(RecordingError, match=r"run\.part1\.mcap"):
        read_run(path)
