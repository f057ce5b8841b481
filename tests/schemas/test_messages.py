"""Wire messages: round trips, rejection reasons at the edge, schema evolution, JSON Schemas."""

from __future__ import annotations

import math

import msgspec
import msgspec.structs as ms
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.core.observation import Hint as CoreHint
from dqpid.core.observation import StepObservation
from dqpid.core.observation import Transition as CoreTransition
from dqpid.errors import DQPIDError, MessageError
from dqpid.schemas import messages as wire
from dqpid.schemas.examples import example_messages, example_plant_state, example_transition
from dqpid.schemas.messages import (
    MAX_BATCH,
    MAX_DOF,
    MAX_MESSAGE_BYTES,
    MESSAGE_TYPES,
    GainCommand,
    PlantState,
    SampleRequest,
    StepResult,
    decode_message,
    encode_message,
    json_schema_for,
    to_json_bytes,
)
from tests.schemas.message_strategies import messages_of

# The tags are a wire contract: changing one breaks every old recording and older peer.
FROZEN_TAGS = {
    "PlantState", "StepResult", "GainCommand", "AgentStatus", "Transition",
    "SampleRequest", "SampleReply", "ReplayStats", "Heartbeat", "Lifecycle", "RunControl",
    "RunMetadata",
}


def reason_of(data: bytes, expected: type | None = None) -> str:
    with pytest.raises(MessageError) as info:
        decode_message(data, expected)
    return info.value.reason


def test_tags_are_the_frozen_set_and_every_type_has_an_example() -> None:
    assert set(wire.TYPES_BY_TAG) == FROZEN_TAGS
    assert tuple(type(m) for m in example_messages()) == MESSAGE_TYPES


@pytest.mark.parametrize("msg", example_messages(), ids=lambda m: type(m).__name__)
def test_example_round_trips_msgpack_and_json(msg: wire.Message) -> None:
    assert decode_message(encode_message(msg), type(msg)) == msg
    assert decode_message(encode_message(msg)) == msg
    assert msgspec.json.decode(to_json_bytes(msg), type=type(msg)) == msg
    assert msgspec.json.decode(to_json_bytes(msg))["type"] == wire.tag_of(type(msg))


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_every_message_type_round_trips(cls: type[wire.Message], data: st.DataObject) -> None:
    msg = data.draw(messages_of(cls))
    assert decode_message(encode_message(msg), cls) == msg
    assert msgspec.json.decode(to_json_bytes(msg), type=cls) == msg


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_is_rejected_with_its_reason(bad: float) -> None:
    state = example_plant_state()
    assert reason_of(encode_message(ms.replace(state, x_m=bad))) == "non_finite"
    assert reason_of(encode_message(ms.replace(state, y_filt=(0.1, bad)))) == "non_finite"
    nested = SampleRequest(learner_id="a1", n=0, seed=0,
                           store=(ms.replace(example_transition(), reward=(bad,)),))
    assert reason_of(encode_message(nested)) == "non_finite"


def test_message_error_is_a_dqpid_error_with_reason_and_detail() -> None:
    with pytest.raises(DQPIDError) as info:
        decode_message(b"\xc1")
    assert isinstance(info.value, MessageError)
    assert info.value.reason == "malformed" and info.value.detail


def test_malformed_payloads() -> None:
    assert reason_of(b"") == "malformed"
    assert reason_of(b"\xc1\xff\x00") == "malformed"
    assert reason_of(msgspec.msgpack.encode([1, 2, 3])) == "malformed"
    assert reason_of(msgspec.msgpack.encode({"type": "NoSuchMessage"})) == "malformed"
    assert reason_of(msgspec.msgpack.encode({"type": "Heartbeat", "service": "agent"})) == (
        "malformed")  # required fields missing
    raw = msgspec.to_builtins(example_plant_state())
    raw["tick"] = "three"
    assert reason_of(msgspec.msgpack.encode(raw)) == "malformed"
    # A valid prefix that fails validation, then trailing garbage (random bytes do this).
    assert reason_of(b"\x93\x01\x02 not a message") == "malformed"
    assert reason_of(bytes(range(256))) == "malformed"


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=64))
def test_any_bytes_decode_or_raise_a_message_error(data: bytes) -> None:
    try:
        decode_message(data)
    except MessageError as exc:
        assert exc.reason in wire.REASONS


def test_wrong_type_when_another_message_was_expected() -> None:
    cmd = GainCommand(agent_id="a1", plant_id="p1", step=0, gains=(1.0,), t_ns=0)
    assert reason_of(encode_message(cmd), PlantState) == "wrong_type"
    assert decode_message(encode_message(cmd), GainCommand) == cmd


def test_oversized_by_item_count_and_by_bytes() -> None:
    state = example_plant_state()
    assert reason_of(encode_message(ms.replace(state, ref=(0.0,) * (MAX_DOF + 1)))) == "oversized"
    batch = (example_transition(),) * (MAX_BATCH + 1)
    assert reason_of(encode_message(SampleRequest(learner_id="a1", n=0, seed=0, store=batch))
                     ) == "oversized"
    assert reason_of(b"\x00" * (MAX_MESSAGE_BYTES + 1)) == "oversized"


@pytest.mark.parametrize("field, value", [
    ("tick", -1), ("t_ns", -5), ("plant_id", "a/b"), ("plant_id", "p*"), ("plant_id", ""),
    ("plant_id", "p1\n"), ("plant_id", "x" * 65),
])
def test_out_of_range_values(field: str, value: object) -> None:
    raw = msgspec.to_builtins(example_plant_state())
    raw[field] = value
    assert reason_of(msgspec.msgpack.encode(raw)) == "out_of_range"


def test_out_of_range_choices_and_probabilities() -> None:
    life = msgspec.to_builtins(wire.Lifecycle(service="agent", id="a1", state="ready"))
    life["state"] = "sleeping"
    assert reason_of(msgspec.msgpack.encode(life)) == "out_of_range"
    status = next(m for m in example_messages() if isinstance(m, wire.AgentStatus))
    assert reason_of(encode_message(ms.replace(status, epsilon=(1.5,)))) == "out_of_range"


class OldStepResult(msgspec.Struct, frozen=True, kw_only=True, tag_field="type",
                    tag="StepResult"):
    """StepResult as an older peer knew it: no e_ticks, no wall_t_ns."""

    plant_id: str
    step: int
    t_ns: int
    y: tuple[float, ...]
    ref: tuple[float, ...]
    ref_step: tuple[float, ...]
    e_start: tuple[float, ...]


class NewerPlantHeartbeat(msgspec.Struct, frozen=True, kw_only=True, tag_field="type",
                          tag="Heartbeat"):
    """Heartbeat as a newer peer might send it, with a field this version does not know."""

    service: str
    id: str
    seq: int
    battery_v: float = 24.1


def test_old_message_without_new_fields_decodes_with_defaults() -> None:
    old = OldStepResult(plant_id="p1", step=3, t_ns=3_000_000_000, y=(0.1, 0.2), ref=(0.3, 0.5),
                        ref_step=(0.3, 0.5), e_start=(0.2, 0.3))
    for decoded in (decode_message(msgspec.msgpack.encode(old), StepResult),
                    msgspec.json.decode(msgspec.json.encode(old), type=StepResult)):
        assert decoded.e_ticks == () and decoded.wall_t_ns == 0
        assert decoded.step == 3 and decoded.y == (0.1, 0.2)


def test_message_with_unknown_extra_field_decodes() -> None:
    newer = NewerPlantHeartbeat(service="plant", id="p1", seq=9)
    decoded = decode_message(msgspec.msgpack.encode(newer), wire.Heartbeat)
    assert decoded == wire.Heartbeat(service="plant", id="p1", seq=9)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_json_schema_root_is_an_object_with_resolvable_refs(cls: type[wire.Message]) -> None:
    schema = json_schema_for(cls)
    assert schema["type"] == "object" and "$ref" not in schema
    assert schema["title"] == cls.__name__
    assert schema["properties"]["type"] == {"enum": [wire.tag_of(cls)]}
    assert set(schema["required"]) >= {"type"}
    defs = schema.get("$defs", {})
    text = msgspec.json.encode(schema).decode()
    for name in defs:
        assert f'"#/$defs/{name}"' in text  # every kept definition is used
    for ref in [part.split('"')[0] for part in text.split('"$ref":"#/$defs/')[1:]]:
        assert ref in defs


def test_nested_schema_keeps_its_definitions() -> None:
    schema = json_schema_for(SampleRequest)
    assert schema["properties"]["store"]["items"] == {"$ref": "#/$defs/Transition"}
    assert set(schema["$defs"]) == {"Transition", "Hint"}


def _fields(cls: type[msgspec.Struct]) -> list[str]:
    return [f.name for f in ms.fields(cls)]


def test_wire_transition_and_hint_mirror_the_core_types() -> None:
    assert _fields(wire.Transition) == _fields(CoreTransition)
    assert _fields(wire.Hint) == _fields(CoreHint)


def test_transition_converts_to_and_from_core_with_numpy_scalars() -> None:
    core = CoreTransition(
        source="a2", seq=np.int64(7), y=(np.float64(0.1), 0.2), ref=(0.3, 0.5),  # type: ignore[arg-type]
        gains=(1.0, 2.0, 0.5, 0.25), reward=(0.9, 0.1), y_next=(0.2, 0.3), ref_next=(0.3, 0.5),
        excited=(np.bool_(True), False), hints=(CoreHint(1, 4, 2, False),),  # type: ignore[arg-type]
    )
    w = wire.Transition.from_core(core)
    assert type(w.seq) is int and type(w.y[0]) is float and type(w.excited[0]) is bool
    assert decode_message(encode_message(w), wire.Transition) == w
    back = w.to_core()
    assert back == CoreTransition(
        source="a2", seq=7, y=(0.1, 0.2), ref=(0.3, 0.5), gains=(1.0, 2.0, 0.5, 0.25),
        reward=(0.9, 0.1), y_next=(0.2, 0.3), ref_next=(0.3, 0.5), excited=(True, False),
        hints=(CoreHint(1, 4, 2, False),),
    )


def test_step_result_carries_a_step_observation() -> None:
    obs = StepObservation(y=np.array([0.3, 0.45]), ref=np.array([0.33, 0.5]),
                          ref_step=np.array([0.2, 0.5]), e_start=np.array([0.2, 0.5]),
                          e_ticks=np.array([[0.1, 0.2], [0.05, 0.1], [0.02, 0.04]]))
    msg = StepResult.from_observation(obs, plant_id="p1", step=4, t_ns=4_000_000_000)
    assert msg.e_ticks == ((0.1, 0.2), (0.05, 0.1), (0.02, 0.04))
    back = decode_message(encode_message(msg), StepResult).observation()
    for name in ("y", "ref", "ref_step", "e_start", "e_ticks"):
        np.testing.assert_array_equal(getattr(back, name), getattr(obs, name))


def test_initial_observation_keeps_an_empty_tick_array_per_dof() -> None:
    obs = StepObservation.initial(np.array([0.0, 0.0]), np.array([0.33, 0.5]))
    msg = StepResult.from_observation(obs, plant_id="p1", step=0, t_ns=0)
    assert msg.e_ticks == ()
    assert msg.observation().e_ticks.shape == (0, 2)


@settings(max_examples=40, deadline=None)
@given(reply=messages_of(wire.SampleReply))
def test_a_reply_built_from_encoded_transitions_is_byte_for_byte_a_sample_reply(
    reply: wire.SampleReply,
) -> None:
    parts = tuple(msgspec.Raw(encode_message(t)) for t in reply.transitions)
    encoded = wire.EncodedSampleReply(learner_id=reply.learner_id, transitions=parts,
                                      stored=reply.stored)
    assert encode_message(encoded) == encode_message(reply)
    assert decode_message(encode_message(encoded), wire.SampleReply) == reply
