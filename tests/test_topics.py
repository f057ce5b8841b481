"""The topic table: docstring and data agree, keys are built and validated in one place."""

from __future__ import annotations

import pytest
import zenoh

from dqpid import topics
from dqpid.errors import BusError
from dqpid.schemas import live
from dqpid.schemas.foxglove import POSE_IN_FRAME
from dqpid.schemas.messages import TYPES_BY_TAG


def docstring_rows() -> list[str]:
    doc = topics.__doc__ or ""
    lines = [line.strip() for line in doc.splitlines() if line.strip().startswith("| ")]
    return lines[1:]  # the first is the header


def test_docstring_table_is_the_topics_data() -> None:
    assert docstring_rows() == [spec.row() for spec in topics.TOPICS]


def test_every_payload_names_a_message_type() -> None:
    for spec in topics.TOPICS:
        if spec.kind in ("liveliness", "wildcard"):
            assert spec.payload == "-"
        elif spec.kind == "recording":
            assert spec.payload == POSE_IN_FRAME
        elif spec.kind == "live":
            name = spec.payload.removeprefix("dqpid.live.")
            assert isinstance(getattr(live, name), type), spec.payload
        else:
            for tag in spec.payload.split("/"):
                assert tag in TYPES_BY_TAG, f"{spec.key}: {tag} is not in schemas.messages"


def test_only_heartbeats_may_be_dropped() -> None:
    dropped = [s.key for s in topics.TOPICS if s.congestion == "drop"]
    assert dropped == ["dqpid/<run>/heartbeat/<service>/<id>"]
    assert all(s.reliability == "reliable" for s in topics.TOPICS if s.congestion == "block")


BUILT = {
    "dqpid/r1/plant/p1/state": topics.plant_state("r1", "p1"),
    "dqpid/r1/plant/p1/step": topics.plant_step("r1", "p1"),
    "dqpid/r1/plant/p1/pose": topics.plant_pose("r1", "p1"),
    "dqpid/r1/plant/p1/tracking": topics.plant_tracking("r1", "p1"),
    "dqpid/r1/agent/a1/learning": topics.agent_learning("r1", "a1"),
    "dqpid/r1/agent/a1/gains": topics.agent_gains("r1", "a1"),
    "dqpid/r1/agent/a1/status": topics.agent_status("r1", "a1"),
    "dqpid/r1/replay/sample/agent0": topics.replay_sample("r1", "agent0"),
    "dqpid/r1/replay/stats": topics.replay_stats("r1"),
    "dqpid/r1/lifecycle/agent/a1": topics.lifecycle("r1", "agent", "a1"),
    "dqpid/r1/heartbeat/agent/a1": topics.heartbeat("r1", "agent", "a1"),
    "dqpid/r1/control": topics.control("r1"),
    "dqpid/r1/meta": topics.meta("r1"),
    "dqpid/r1/alive/agent/a1": topics.alive("r1", "agent", "a1"),
}


@pytest.mark.parametrize("expected, built", BUILT.items())
def test_builders_make_the_documented_keys(expected: str, built: str) -> None:
    assert built == expected
    zenoh.KeyExpr(built)  # raises if Zenoh does not accept it
    spec, parts = topics.match(built)
    assert spec.key.replace("<run>", "r1").count("/") == built.count("/")
    assert parts["run"] == "r1"


def test_every_table_row_has_a_builder() -> None:
    matched = {topics.match(k)[0].key for k in BUILT.values()}
    assert matched == {s.key for s in topics.TOPICS if s.kind != "wildcard"}


def test_wildcards_cover_the_run_only() -> None:
    everything = zenoh.KeyExpr(topics.everything("r1"))
    assert str(everything) == "dqpid/r1/**"
    assert all(everything.includes(k) for k in BUILT.values())
    assert not everything.includes(topics.plant_state("r2", "p1"))
    alive = zenoh.KeyExpr(topics.alive_all("r1"))
    assert alive.includes(topics.alive("r1", "plant", "p1"))
    assert not alive.includes(topics.lifecycle("r1", "plant", "p1"))
    assert zenoh.KeyExpr(topics.lifecycle_all("r1")).includes(topics.lifecycle("r1", "x", "y"))
    for every, one in ((topics.heartbeat_all, topics.heartbeat("r1", "x", "y")),
                       (topics.agent_status_all, topics.agent_status("r1", "a1")),
                       (topics.replay_sample_all, topics.replay_sample("r1", "a1"))):
        assert zenoh.KeyExpr(every("r1")).includes(one)
        assert not zenoh.KeyExpr(every("r2")).includes(one)
    assert zenoh.KeyExpr(topics.everything()).includes(topics.plant_state("r2", "p1"))


def test_keys_are_told_apart_by_run_and_shortened_for_logs() -> None:
    key = topics.plant_state("r1", "p1")
    assert topics.in_run(key, "r1") and not topics.in_run(key, "r")
    assert topics.relative(key, "r1") == "plant/p1/state"
    assert topics.relative(key, "r2") == key  # another run's key keeps its prefix


def test_match_names_the_placeholders() -> None:
    spec, parts = topics.match("dqpid/run-7/lifecycle/replay/r.0")
    assert spec is topics.LIFECYCLE
    assert parts == {"run": "run-7", "service": "replay", "id": "r.0"}


@pytest.mark.parametrize("key", ["dqpid/r1/plant/p1", "dqpid/r1/nothing", "other/r1/control",
                                 "dqpid/r1/plant/p1/state/extra", "dqpid/r*/control"])
def test_match_rejects_keys_outside_the_table(key: str) -> None:
    with pytest.raises(BusError, match="not a DQPID topic"):
        topics.match(key)


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "**", "$x", "a?b", "a#b", "-lead", ".hidden",
                                 "x" * 65, "p1\n", "sp ace"])
def test_unsafe_ids_are_refused(bad: str) -> None:
    with pytest.raises(BusError, match="must match"):
        topics.plant_state("r1", bad)
    with pytest.raises(BusError):
        topics.everything(bad)


def test_longest_id_is_accepted() -> None:
    assert topics.agent_status("r1", "a" * 64).endswith("/" + "a" * 64 + "/status")


def test_wildcard_fills_given_parts_and_stars_the_rest() -> None:
    from dqpid.topics import AGENT_GAINS, CONTROL, LIFECYCLE, wildcard

    assert wildcard(AGENT_GAINS) == "dqpid/*/agent/*/gains"
    assert wildcard(AGENT_GAINS, run="r1", agent="agent0") == "dqpid/r1/agent/agent0/gains"
    assert wildcard(LIFECYCLE, service="plant") == "dqpid/*/lifecycle/plant/*"
    assert wildcard(CONTROL) == "dqpid/*/control"
    with pytest.raises(BusError, match="placeholder"):
        wildcard(CONTROL, agent="agent0")
    with pytest.raises(BusError):
        wildcard(AGENT_GAINS, agent="a/b")
