"""`dqpid recover`: a torn recording becomes a complete, indexed MCAP with every intact record."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from dqpid.analysis.recording import read_run
from dqpid.cli import main
from dqpid.errors import RecordingError
from dqpid.recording import McapRecorder
from dqpid.recovery import is_complete, keep_torn, recover, recover_parts
from dqpid.schemas.examples import example_plant_state
from dqpid.schemas.messages import RunMetadata

TOPIC = "dqpid/r1/plant/p1/state"


def recording(path: Path, ticks: int, flush_every: int = 10) -> tuple[int, int]:
    """A recording of `ticks` PlantStates flushed every `flush_every`, left unfinished (as a
    killed logger leaves it); (file size at the last flush, ticks flushed)."""
    meta = RunMetadata(run_id="r1", scenario_toml="", seed=1, scenario_name="t")
    rec = McapRecorder(path, meta, chunk_size=1 << 20)
    flushed = size = 0
    for k in range(ticks):
        rec.write(TOPIC, example_plant_state(tick=k))
        if (k + 1) % flush_every == 0:
            rec.flush()
            flushed, size = k + 1, path.stat().st_size
    rec._part.writer.flush()  # a chunk written after the last fsync, then the kill
    rec._part.file.flush()
    return size, flushed


def ticks_indexed(path: Path) -> list[int]:
    """The ticks an indexed (footer-first) reader finds."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [json.loads(m.data)["tick"] for _, c, m in reader.iter_messages()
                if c.topic == TOPIC]


def test_a_file_without_footer_is_rewritten_complete_in_place(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    recording(path, 25)
    assert not is_complete(path)
    with open(path, "rb") as f, pytest.raises(McapError):
        make_reader(f).get_summary()
    done = recover(path)
    assert done.rewritten and done.lost_bytes == 0 and done.path == path
    assert ticks_indexed(path) == list(range(25))
    assert is_complete(path) and not list(tmp_path.glob(".*recovering"))
    run = read_run(path)
    assert run.complete and run.recovered == ({"path": str(path), "messages": 50,
                                               "lost_bytes": 0,
                                               "torn_copy": str(tmp_path / "run.mcap.torn")},)
    assert run.recorder_counts is None  # the writer's own counts died with it
    assert recover(path).rewritten is False  # complete now: left alone


def test_a_torn_chunk_is_cut_off_and_its_bytes_counted(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    size, flushed = recording(path, 25)
    whole = path.read_bytes()
    cut = size + (len(whole) - size) // 2  # inside the chunk written after the last flush
    path.write_bytes(whole[:cut])
    out = tmp_path / "fixed.mcap"
    assert main(["recover", str(path), "--out", str(out)]) == 0
    assert ticks_indexed(out) == list(range(flushed))
    assert read_run(out).lost_bytes == cut - size
    assert path.read_bytes() == whole[:cut]  # --out leaves the source as it was


def test_every_torn_part_of_a_run_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recording(tmp_path / "run.mcap", 10)
    recording(tmp_path / "run.part1.mcap", 10)
    assert [r.path.name for r in recover_parts(tmp_path / "run.mcap")] == ["run.mcap",
                                                                         "run.part1.mcap"]
    assert main(["recover", str(tmp_path)]) == 0
    assert "every part of" in capsys.readouterr().out


def test_nothing_to_recover_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert main(["recover", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no intact MCAP header" in err
    with pytest.raises(RecordingError):
        recover(bad)
    assert main(["recover", str(tmp_path / "missing.mcap")]) == 2


def test_in_place_the_torn_original_is_kept_and_the_command_says_where(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.mcap"
    size, flushed = recording(path, 25)
    whole = path.read_bytes()
    torn = whole[:size + (len(whole) - size) // 2]  # cut inside the chunk after the last flush
    path.write_bytes(torn)
    assert main(["recover", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == f"dqpid recover: the torn original is kept as {path}.torn"
    assert (tmp_path / "run.mcap.torn").read_bytes() == torn  # byte for byte as it was
    assert ticks_indexed(path) == list(range(flushed))


def test_an_earlier_torn_copy_is_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    (tmp_path / "run.mcap.torn").write_bytes(b"an earlier recovery's original")
    recording(path, 10)
    original = path.read_bytes()
    done = recover(path)
    assert done.torn_copy == tmp_path / "run.mcap.torn2"
    assert (tmp_path / "run.mcap.torn").read_bytes() == b"an earlier recovery's original"
    assert (tmp_path / "run.mcap.torn2").read_bytes() == original


def test_without_hard_links_the_torn_original_is_copied(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno
    import os

    def no_links(src: object, dest: object) -> None:
        raise OSError(errno.EPERM, "Operation not permitted")  # e.g. a FAT or SMB mount

    path = tmp_path / "run.mcap"
    path.write_bytes(b"torn bytes")
    monkeypatch.setattr(os, "link", no_links)
    assert keep_torn(path) == tmp_path / "run.mcap.torn"
    assert keep_torn(path) == tmp_path / "run.mcap.torn2"  # the first is not overwritten
    assert (tmp_path / "run.mcap.torn").read_bytes() == b"torn bytes"
    assert (tmp_path / "run.mcap.torn").stat().st_ino != path.stat().st_ino


def test_a_recovery_that_fails_leaves_no_torn_copy_behind(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError):
        recover(bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"]  # as it was


def test_with_out_the_source_is_left_alone_and_not_copied(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    recording(path, 10)
    done = recover(path, tmp_path / "fixed.mcap")
    assert done.torn_copy is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fixed.mcap", "run.mcap"]
