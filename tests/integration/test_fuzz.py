"""Hypothesis fuzzing of every key and queryable a supervised run listens to, while it runs.

Payloads are random bytes, valid messages of every wire type (random ids, so none is addressed
to this run's plant or agent), and valid messages with a NaN or infinity spliced into a float.
Whatever arrives, no service may crash, each rejection is counted by a known reason, and every
learning step still runs with exactly the gains the agent commanded.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dqpid import topics
from dqpid.schemas.messages import MESSAGE_TYPES, REASONS, GainCommand, PlantState, encode_message
from tests.integration.conftest import Launch
from tests.integration.run_harness import bus_probe, scenario_variant
from tests.schemas.message_strategies import messages_of

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

STEPS = 3000  # long enough to outlast the fuzzing on an idle machine
# Every reason a receiving edge may give: the codec's, then the services' own checks.
KNOWN_REASONS = set(REASONS) | {
    "wrong_plant", "wrong_agent", "wrong_run", "wrong_shape", "no_ticks", "old_step",
    "future_step", "duplicate_step", "beyond_steps", "gains_above_max", "gains_invalid",
    "gains_negative", "gains_non_finite", "gains_wrong_length", "duplicate",
    "too_many_sources", "n_too_large", "source_mismatch", "replay_wrong_learner",
    "unsealed", "superseded", "seq_ahead", "key_mismatch",
}


def _with_non_finite(msg: msgspec.Struct, value: float) -> bytes | None:
    """The message with its first float field set to `value` (None if it has no float field)."""
    raw = msgspec.to_builtins(msg)
    for key, field in raw.items():
        if isinstance(field, float):
            raw[key] = value
            return msgspec.msgpack.encode(raw)
        if isinstance(field, list) and field and isinstance(field[0], float):
            raw[key] = [value, *field[1:]]
            return msgspec.msgpack.encode(raw)
    return None


valid_messages = st.one_of(*(messages_of(cls) for cls in MESSAGE_TYPES))
payloads = st.one_of(
    st.binary(max_size=4096),
    valid_messages.map(encode_message),
    st.builds(_with_non_finite, valid_messages, st.sampled_from([float("nan"), float("inf")]))
    .filter(lambda b: b is not None),
)


def test_fuzzed_payloads_on_every_key_are_counted_and_never_applied(
    launch: Launch, tmp_path: Path
) -> None:
    # --insecure: an open bus, where the fuzzer's samples reach the services' edges.
    run = launch(scenario_variant("husky", tmp_path / "husky.toml", steps=STEPS), "--quiet",
                 "--insecure")
    with bus_probe(run) as probe:
        run_id, session = probe.run_id, probe.session
        probe.wait_step("agent0", 10, run)
        keys = [topics.agent_gains(run_id, "agent0"), topics.control(run_id),
                topics.plant_step(run_id, "plant0"), topics.meta(run_id)]
        pubs = [session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK,
                                          reliability=zenoh.Reliability.RELIABLE) for k in keys]
        sample_key = topics.replay_sample(run_id, "agent0")

        @settings(max_examples=150, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(payload=payloads, target=st.integers(0, len(keys)))
        def send(payload: bytes, target: int) -> None:
            if target == len(keys):
                list(session.get(sample_key, payload=payload, timeout=2.0))
            else:
                pubs[target].put(payload)

        send()
        for pub in pubs:
            pub.undeclare()
        probe.poll()
        assert probe.steps["agent0"] < STEPS, "the run ended before the fuzzing did"

    assert run.wait(180) == 0, run.stderr()
    summary, rec = run.summary(), run.recording()
    assert sum(summary["rejected"].values()) > 0
    assert set(summary["rejected"]) <= KNOWN_REASONS, summary["rejected"]
    for sid, svc in summary["services"].items():
        assert svc["exit_code"] == 0 and svc["restarts"] == 0, sid
    ticks = [m.tick for m in rec.of_type(PlantState)]
    assert ticks == list(range(STEPS * 10))
    mine = {m.step: m.gains for m in rec.of_type(GainCommand)
            if m.plant_id == "plant0" and m.agent_id == "agent0"}
    applied = {m.tick // 10: m.gains for m in rec.of_type(PlantState)}
    assert all(applied[k] == mine[k] for k in range(STEPS))
    print(f"FIGURES fuzz: rejected {summary['rejected']}")
