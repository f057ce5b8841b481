"""docs/plant-protocol.md and docs/schemas/*.json are what dqpid.plant_protocol makes of the
topic table and the wire Structs (`make protocol` regenerates them)."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest

from dqpid import topics
from dqpid.plant_protocol import (
    MODE_RATES,
    PAGE,
    ROBOT_PACKAGES,
    SCHEMA_DIR,
    page,
    plant_rows,
    robot_pins,
    schema_files,
)
from dqpid.schemas.examples import example_messages
from dqpid.schemas.messages import encode_message, tag_of

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_the_shipped_page_is_the_generated_one() -> None:
    assert (DOCS / PAGE).read_text(encoding="utf-8") == page(), \
        "docs/plant-protocol.md is out of date: run `make protocol`"


def test_the_shipped_schemas_are_the_generated_ones() -> None:
    shipped = {p.name: p.read_text(encoding="utf-8") for p in (DOCS / SCHEMA_DIR).glob("*.json")}
    assert shipped == schema_files(), "docs/schemas/ is out of date: run `make protocol`"


def test_the_page_names_every_topic_a_plant_speaks_with_both_rates() -> None:
    text = page()
    rows = plant_rows()
    assert {spec for spec, _ in rows} >= {topics.PLANT_STATE, topics.PLANT_STEP,
                                          topics.AGENT_GAINS, topics.CONTROL}
    for spec, role in rows:
        lock, real = (r.replace("<", "\\<") for r in MODE_RATES[spec.key])  # no code spans
        key = spec.key.removeprefix(topics.PREFIX)  # in a code span: as it is, no escapes
        assert f"| {role} | `{key}` | {spec.payload} | {spec.qos()} | {lock} | {real} |" in text
    assert "| key under dqpid/\\<run\\>/ |" in text  # outside a code span: escaped
    spans = text.replace("```", "").split("`")[1::2]
    assert spans and not [s for s in spans if "\\<" in s or "\\>" in s]  # a \ would show
    for tag in ("PlantState", "StepResult", "GainCommand", "RunControl", "Lifecycle"):
        assert f"### {tag}" in text


def test_a_plant_topic_without_a_rate_fails_the_generation(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    rates = dict(MODE_RATES)
    del rates[topics.PLANT_STATE.key]
    monkeypatch.setattr("dqpid.plant_protocol.MODE_RATES", rates)
    with pytest.raises(KeyError, match="no per-mode rate for plant topic"):
        page()


def test_every_example_message_is_valid_under_its_published_schema_keys() -> None:
    """The schema's required fields are exactly what a message must carry on the wire."""
    for msg in example_messages():
        schema = json.loads((DOCS / SCHEMA_DIR / f"{tag_of(type(msg))}.json").read_text())
        raw = msgspec.msgpack.decode(encode_message(msg))
        assert set(schema["required"]) <= set(raw) <= set(schema["properties"])
        assert raw["type"] in schema["properties"]["type"]["enum"]


def test_the_robot_is_told_the_pinned_versions_of_the_examples_packages(tmp_path: Path) -> None:
    pins = robot_pins()
    assert list(pins) == list(ROBOT_PACKAGES) == ["eclipse-zenoh", "msgspec", "numpy"]
    line = "pip install " + " ".join(f"{name}=={version}" for name, version in pins.items())
    assert line in page()
    readme = (DOCS.parent / "README.md").read_text(encoding="utf-8")
    assert line in readme, "README.md's robot install line is not constraints.txt's"
    lock = tmp_path / "constraints.txt"
    lock.write_text("eclipse-zenoh==1.0.0\nnumpy==2.0.0\n")
    with pytest.raises(KeyError, match="pins no version of \\['msgspec'\\]"):
        robot_pins(lock)
