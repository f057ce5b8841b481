"""`dqpid run --live`: a real run watched through the Foxglove WebSocket protocol.

A client that speaks the protocol (tests/services/live/foxglove_client.py) connects with
subprotocol foxglove.sdk.v1, reads serverInfo and the advertised channels, subscribes to every
channel as it appears and decodes the binary message frames until the run ends and the server
goes away. What it saw is compared with the run's own MCAP recording: the same topics with the
same schema names and JSON Schemas, every plant of a fleet, PlantStates stamped a tick
apart (paced lockstep and realtime alike), not a step's ten at once, and the once-only
RunMetadata, which the live view resends when the viewer subscribes. On loopback a viewer needs
nothing; beyond it (a wildcard bind here, reached at 127.0.0.1) only over wss, trusting the
run's CA, with the run's live token, and every other attempt is refused and counted.
"""

from __future__ import annotations

import json
import socket
import ssl
from collections import defaultdict
from pathlib import Path

import msgspec
import numpy as np
import pytest
from mcap.reader import make_reader
from websockets.exceptions import InvalidStatus

from dqpid import topics
from dqpid.bus import free_tcp_port
from dqpid.bus.run_credentials import load_credentials
from dqpid.schemas.messages import PlantState
from dqpid.schemas.scenario import load_scenario, scenario_to_toml
from tests.integration.conftest import Launch
from tests.integration.run_harness import scenario_variant
from tests.services.live.foxglove_client import FoxgloveClient

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def watch(url: str, tls: ssl.SSLContext | None = None) -> FoxgloveClient:
    """Everything a viewer that stays connected for the whole run receives."""
    with FoxgloveClient.open(url, timeout_s=60.0, ssl=tls) as client:
        client.next_op("advertise")
        client.subscribe_new()
        while client.receive(timeout_s=0.5):
            client.subscribe_new()
    return client


def mcap_channels(path: Path) -> dict[str, tuple[str, bytes]]:
    """topic -> (schema name, schema bytes) of a recording."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return {c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].data)
            for c in summary.channels.values()}


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_run_is_watched_live_on_the_recordings_channels(launch: Launch, tmp_path: Path,
                                                          mode: str) -> None:
    port = free_tcp_port()
    if mode == "lockstep":  # a fleet of two, paced to 20x real time
        path = scenario_variant("husky-fleet", tmp_path / "live.toml", steps=15)
        run = launch(path, "--live", str(port), "--pace", "20", "--quiet")
    else:  # one plant on the clock, 5x real time
        path = scenario_variant("husky", tmp_path / "live.toml", steps=8)
        sc = load_scenario(path)
        sc = msgspec.structs.replace(sc, timing=msgspec.structs.replace(sc.timing,
                                                                        time_scale=5.0))
        path.write_text(scenario_to_toml(sc))
        run = launch(path, "--live", f"127.0.0.1:{port}", "--mode", "realtime", "--quiet")
    client = watch(f"ws://127.0.0.1:{port}")
    assert run.wait(90) == 0, run.stderr()
    plants = run.scenario().services.plants
    assert f"ws://127.0.0.1:{port}" in run.stdout()
    assert run.run_id in client.server_info["name"]

    advertised = {c["topic"]: c for c in client.channels.values()}
    recorded = mcap_channels(run.out / "run.mcap")
    shared = set(advertised) & set(recorded)
    for i in range(plants):
        for key in (topics.plant_state, topics.plant_step, topics.plant_pose):
            assert key(run.run_id, f"plant{i}") in shared
        assert topics.plant_tracking(run.run_id, f"plant{i}") in advertised
        assert topics.agent_learning(run.run_id, f"agent{i}") in advertised
    for topic in shared:  # the same schema names and JSON Schemas as the MCAP
        chan = advertised[topic]
        assert chan["encoding"] == "json" and chan["schemaEncoding"] == "jsonschema"
        assert (chan["schemaName"], json.loads(chan["schema"])) == (
            recorded[topic][0], json.loads(recorded[topic][1])), topic
    pose = advertised[topics.plant_pose(run.run_id, "plant0")]
    assert pose["schemaName"] == "foxglove.PoseInFrame"

    states: dict[str, list[tuple[int, PlantState]]] = defaultdict(list)
    for frame in client.frames:
        if frame.topic.endswith("/state"):
            state = msgspec.convert(frame.message, PlantState)
            states[state.plant_id].append((frame.log_time_ns, state))
    assert sorted(states) == [f"plant{i}" for i in range(plants)]
    for seen in states.values():
        stamps = np.array([t for t, _ in seen])
        assert (np.diff(stamps) > 0).all()  # one tick at a time, not a step's ten at once
        assert [s.wall_t_ns for _, s in seen] == list(stamps)  # stamped when the tick happened
    live = run.summary()["services"]["live0"]
    assert (live["exit_code"], live["restarts"]) == (0, 0)
    assert not [k for k in live["counters"] if k.startswith("viewers_")]  # no gate on loopback
    counts = run.recording().counts
    for pid, seen in states.items():  # it served every tick the logger recorded
        served = live["counters"][f"served:plant/{pid}/state"]
        assert served == counts[topics.plant_state(run.run_id, pid)] >= 10 * run.scenario().steps
        assert served >= len(seen)  # the viewer saw them from when it joined
    tracking = [f.message for f in client.frames if f.topic.endswith("/tracking")]
    some = tracking[-1]["dofs"]["v_x"]
    assert some["error"] == pytest.approx(some["set_point"] - some["measurement"])
    # Latched: the RunMetadata goes out once, before the viewer can have subscribed to its
    # channel; the live view resends it on the subscription.
    meta = [f.message for f in client.frames if f.topic == topics.meta(run.run_id)]
    assert [m["run_id"] for m in meta] == [run.run_id]
    assert live["counters"]["resent"] >= 1


def refused(url: str, tls: ssl.SSLContext) -> int:
    """The HTTP status of a refused attempt (tried until the live view listens)."""
    with pytest.raises(InvalidStatus) as refusal, \
            FoxgloveClient.open(url, timeout_s=60.0, ssl=tls):
        pass
    return refusal.value.response.status_code


def test_beyond_loopback_only_a_viewer_with_the_runs_token_watches(launch: Launch,
                                                                   tmp_path: Path) -> None:
    port = free_tcp_port()
    path = scenario_variant("husky", tmp_path / "live.toml", steps=15)
    run = launch(path, "--live", f"0.0.0.0:{port}", "--pace", "5", "--quiet")
    base = f"wss://127.0.0.1:{port}"
    run.wait_state("starting")  # its files (credentials, tls/) are written before that
    ca = ssl.create_default_context(cafile=str(run.out / "tls" / "ca.pem"))
    assert refused(base, ca) == 401
    creds = load_credentials(run.out / "credentials.json")
    assert refused(f"{base}/?token={creds.live_token[::-1]}", ca) == 401
    client = watch(f"{base}/?token={creds.live_token}", ca)
    assert run.wait(90) == 0, run.stderr()
    assert f"wss://{socket.gethostname()}:{port}/?token=<live_token>" in run.stdout()
    assert ("live view live0: 1 viewers admitted, 2 refused (no_token 1, wrong_token 1)"
            in run.stdout())
    assert creds.live_token not in run.stdout() + run.stderr()
    assert creds.live_token not in (run.out / "logs" / "live-live0.log").read_text()
    assert any(f.topic.endswith("/plant0/state") for f in client.frames)
    live = run.summary()["services"]["live0"]
    assert live["exit_code"] == 0
    assert {k: v for k, v in live["counters"].items() if k.startswith("viewers_")} == {
        "viewers_admitted": 1, "viewers_refused:no_token": 1, "viewers_refused:wrong_token": 1}
