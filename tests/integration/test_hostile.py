"""Hostile messages on every key a supervised run listens to, while it runs.

A test peer joins the bus of a running `dqpid run` (husky, lockstep) and sends, on each of the
plant's gains key, the control key, the replay's insert key, the agent's plant step key and the
meta key, and as queries to the replay's sample queryable: random bytes, a valid message of the
wrong type, a message with NaN values, a message with too many values, a payload above the size
limit and a message with an out-of-range field; plus well-formed messages addressed to the wrong
plant or run. The run must still complete every step exactly as planned, and summary.json must
count each rejection by reason for each service that received it (the logger records what is
valid but not wanted on a key as dropped "wrong_type"). The run is `--insecure` (an open bus the
peer can join); the gains, control and step keys and the replay's queries carry the run's seal,
which the services check before anything else: whatever the peer sends there, and in the
replay's queries, is "unsealed" (the reasons of each payload are counted where no seal is
checked: the logger, and the services' own tests).
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
import zenoh

from dqpid import topics
from dqpid.schemas.messages import (
    MAX_MESSAGE_BYTES,
    GainCommand,
    Heartbeat,
    PlantState,
    RunControl,
    SampleRequest,
    StepResult,
    Transition,
    encode_message,
)
from tests.integration.conftest import Launch
from tests.integration.run_harness import bus_probe, scenario_variant

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

NAN = float("nan")
STEPS = 500


def nan_message(key: str) -> bytes:
    """A message of the type the key carries (if it has floats) with NaN values."""
    if key.endswith("/gains") or key.endswith("/control") or key.endswith("/meta"):
        return encode_message(GainCommand(agent_id="agent0", plant_id="plant0", step=3,
                                          gains=(NAN, 1.0, 1.0, 1.0), t_ns=0))
    if key.endswith("/step"):
        return encode_message(StepResult(plant_id="plant0", step=3, t_ns=0, y=(NAN, 0.0),
                                         ref=(0.0, 0.0), ref_step=(0.0, 0.0),
                                         e_start=(0.0, 0.0), e_ticks=((0.0, 0.0),)))
    tr = Transition(source="agent0", seq=10**6, y=(0.0, 0.0), ref=(0.0, 0.0),
                    gains=(1.0, 1.0, 1.0, 1.0), reward=(NAN, 0.0), y_next=(0.0, 0.0),
                    ref_next=(0.0, 0.0), excited=(True, True))
    return encode_message(SampleRequest(learner_id="agent0", n=0, seed=0, store=(tr,)))


def hostile_payloads(key: str, rng: random.Random) -> dict[str, bytes]:
    """Reason the receiving edge must give -> payload."""
    return {
        "malformed": rng.randbytes(300),
        "wrong_type": encode_message(Heartbeat(service="intruder", id="x0", seq=1)),
        "non_finite": nan_message(key),
        "oversized": encode_message(GainCommand(agent_id="agent0", plant_id="plant0", step=3,
                                                gains=(1.0,) * 100, t_ns=0)),
        "oversized:bytes": b"\x00" * (MAX_MESSAGE_BYTES + 1),
        "out_of_range": encode_message(GainCommand(agent_id="agent0", plant_id="plant0",
                                                   step=-1, gains=(1.0,) * 4, t_ns=0)),
    }


def add(counts: dict[str, int], reason: str, n: int = 1) -> None:
    reason = reason.split(":")[0]
    counts[reason] = counts.get(reason, 0) + n


def test_hostile_messages_are_counted_and_the_run_completes(launch: Launch, tmp_path: Path,
                                                             ) -> None:
    # --insecure: an open bus, where the hostile samples reach the services' edges.
    run = launch(scenario_variant("husky", tmp_path / "husky.toml", steps=STEPS), "--quiet",
                 "--insecure")
    rng = random.Random(20261213)
    expected: dict[str, dict[str, int]] = {s: {} for s in ("plant0", "agent0", "replay0",
                                                            "logger0")}
    dropped: dict[str, int] = {}
    with bus_probe(run) as probe:
        run_id, s = probe.run_id, probe.session
        probe.wait_step("agent0", 20, run)
        subscribers = {  # key -> services whose subscription expects one type there
            topics.agent_gains(run_id, "agent0"): ["plant0"],
            topics.control(run_id): ["plant0", "agent0"],
            topics.plant_step(run_id, "plant0"): ["agent0"],
            topics.meta(run_id): [],
        }
        for key, services in subscribers.items():
            pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                      reliability=zenoh.Reliability.RELIABLE)
            for reason, payload in hostile_payloads(key, rng).items():
                pub.put(payload)
                for sid in services:  # these keys must carry the run's seal, checked first
                    add(expected[sid], "unsealed")
                if reason == "wrong_type":  # the logger decodes anything; its recorder refuses
                    add(dropped, reason)
                else:
                    add(expected["logger0"], reason)
            pub.undeclare()
        # Well-formed but addressed elsewhere: never applied, counted by the addressee check.
        s.put(topics.agent_gains(run_id, "agent0"), encode_message(GainCommand(
            agent_id="agent0", plant_id="plant9", step=25, gains=(0.5,) * 4, t_ns=0)))
        s.put(topics.control(run_id), encode_message(RunControl(action="stop", run_id="intruder")))
        s.put(topics.plant_step(run_id, "plant0"), encode_message(StepResult(
            plant_id="plant9", step=25, t_ns=0, y=(0.0, 0.0), ref=(0.0, 0.0),
            ref_step=(0.0, 0.0), e_start=(0.0, 0.0), e_ticks=((0.0, 0.0),))))
        add(expected["plant0"], "unsealed", 2)  # not the run's, whatever it says
        add(expected["agent0"], "unsealed", 2)
        sample_key = topics.replay_sample(run_id, "agent0")
        for reason, payload in hostile_payloads(sample_key, rng).items():
            replies = list(s.get(sample_key, payload=payload, timeout=5.0))
            assert all(r.ok is None for r in replies), reason  # declined, never answered
            add(expected["replay0"], "unsealed")
        probe.poll()
        assert probe.steps["agent0"] < STEPS, "the run ended before the hostile messages"

    assert run.wait(120) == 0, run.stderr()
    summary, rec = run.summary(), run.recording()
    for sid, want in expected.items():
        assert summary["services"][sid]["rejected"] == want, sid
    total: dict[str, int] = {}
    for want in expected.values():
        for reason, n in want.items():
            add(total, reason, n)
    assert summary["supervisor"]["rejected"] == {}
    assert summary["rejected"] == dict(sorted(total.items()))
    assert summary["recording"]["dropped"] == dropped == rec.dropped
    ticks = [m.tick for m in rec.of_type(PlantState)]
    assert ticks == list(range(STEPS * 10))  # every step ran once, with the agent's gains
    mine = [m for m in rec.of_type(GainCommand) if m.plant_id == "plant0"]
    assert sorted({m.step for m in mine}) == list(range(STEPS))
    applied = {m.tick // 10: m.gains for m in rec.of_type(PlantState)}
    commanded = {m.step: m.gains for m in mine}
    assert all(applied[k] == commanded[k] for k in range(STEPS))
    print(f"FIGURES hostile: rejected {summary['rejected']}, logger dropped {rec.dropped}, "
          f"{STEPS}/{STEPS} steps with the agent's gains")
