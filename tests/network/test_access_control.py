"""Access control at the router: usrpwd authentication and Zenoh ACL rules (loopback only).

The router process (`dqpid service router --credentials-file F --agent-user ... --service-user
...`) is the only way between sessions, which are Zenoh clients of it. Proven:
- without credentials (or with a wrong password) a client cannot even open a session, and a
  peer without credentials gets nothing through: it neither reads plant state nor publishes
  gains;
- an authenticated user the rules do not name gets nothing either (default deny);
- a service user reads the run but its gain commands never reach the plant, while an agent
  user's do, and an agent user bound to agent0 cannot command as agent1;
- an agent user cannot stop the run or publish plant data; with `--supervisor-user`, only that
  user's run control arrives (a service user's no longer does);
- against the real plant service: a service user's GainCommand leaves the plant at 0 steps run
  (the command was filtered; the supervisor's later stop arrives), while the agent user's, or
  the service user's at a router without ACL, runs the step with those gains.
"Never arrived" is decided by a sentinel where possible: a message the same session may send,
put after the denied one and received by the SAME subscription (Zenoh hands one
subscription's samples from one sender over in order; two subscriptions of one session may see
them reordered, which is why the plant test waits for the step instead).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from dqpid import topics
from dqpid.bus import (
    LivelinessWatch,
    Publisher,
    Subscription,
    access_control_rules,
    declare_alive,
    free_tcp_port,
    loopback,
    open_session,
    request,
    zenoh_config,
)
from dqpid.errors import BusError
from dqpid.schemas.examples import example_transition
from dqpid.schemas.messages import (
    GainCommand,
    Heartbeat,
    Lifecycle,
    PlantState,
    RunControl,
    SampleReply,
    SampleRequest,
    StepResult,
    encode_message,
)

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

RUN = "acl"
USERS = {"learner": "l-pw", "fleet": "f-pw", "plantsvc": "p-pw", "watcher": "w-pw",
         "stranger": "s-pw", "boss": "b-pw"}
ACL_ARGS = ["--agent-user", "learner=agent0", "--agent-user", "fleet",
            "--service-user", "plantsvc", "--service-user", "watcher"]
GRACE_S = 1.0  # for the few checks without a sentinel: what did not arrive by then


# --- the rules as data ----------------------------------------------------------------------
def test_rules_allow_gains_only_to_agent_users() -> None:
    acl = access_control_rules({"learner": "agent0", "fleet": None}, ["plantsvc"], run="r1")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    policies = {p["id"]: p for p in acl["policies"]}
    subjects = {s["id"]: s["usernames"] for s in acl["subjects"]}
    assert rules["dqpid-agent-0"]["key_exprs"] == [
        "dqpid/r1/agent/agent0/gains", "dqpid/r1/agent/agent0/status",
        "dqpid/r1/lifecycle/agent/agent0", "dqpid/r1/heartbeat/agent/agent0"]
    replay = rules["dqpid-agent-0-replay"]
    assert (replay["messages"], replay["flows"]) == (["query"], ["ingress"])
    assert replay["key_exprs"] == ["dqpid/r1/replay/sample/agent0"]
    assert rules["dqpid-agent-1-replay"]["key_exprs"] == ["dqpid/r1/replay/sample/*"]
    assert "query" not in rules["dqpid-observe"]["messages"]  # nobody else sends a query
    assert rules["dqpid-agent-1"]["key_exprs"][0] == "dqpid/r1/agent/*/gains"
    assert all(r["permission"] == "allow" for r in acl["rules"])
    publish = rules["dqpid-publish"]
    assert publish["messages"] == ["put"] and publish["flows"] == ["ingress"]
    assert "dqpid/r1/plant/*/state" in publish["key_exprs"]
    assert "dqpid/r1/control" in publish["key_exprs"]  # no supervisor user: the services'
    assert not any("/agent/" in k or "replay/sample" in k for k in publish["key_exprs"])
    assert subjects == {"dqpid-agent-0": ["learner"], "dqpid-agent-1": ["fleet"],
                        "dqpid-services": ["plantsvc"]}
    assert policies["dqpid-services"]["rules"] == ["dqpid-observe", "dqpid-deliver",
                                                   "dqpid-publish", "dqpid-answer", "dqpid-alive"]
    assert policies["dqpid-agent-0"]["rules"] == ["dqpid-observe", "dqpid-deliver",
                                                  "dqpid-agent-0", "dqpid-agent-0-replay",
                                                  "dqpid-agent-0-alive"]
    # Only the services answer replay queries; each agent declares only its own token.
    assert rules["dqpid-answer"]["key_exprs"] == ["dqpid/r1/replay/sample/*"]
    assert "reply" not in rules["dqpid-observe"]["messages"]
    assert rules["dqpid-agent-0-alive"]["key_exprs"] == ["dqpid/r1/alive/agent/agent0"]
    assert "dqpid/r1/alive/supervisor/*" in rules["dqpid-alive"]["key_exprs"]
    zenoh_config("router", access_control=acl)  # Zenoh accepts every key and value


def test_with_a_supervisor_user_only_it_controls_the_run() -> None:
    acl = access_control_rules({"learner": "agent0"}, ["plantsvc"], supervisors=["boss"])
    rules = {r["id"]: r for r in acl["rules"]}
    assert not {"dqpid/*/control", "dqpid/*/meta"} & set(rules["dqpid-publish"]["key_exprs"])
    assert rules["dqpid-supervise"]["key_exprs"][:2] == ["dqpid/*/control", "dqpid/*/meta"]
    assert {s["id"]: s["usernames"] for s in acl["subjects"]}["dqpid-supervisors"] == ["boss"]
    zenoh_config("router", access_control=acl)


@pytest.mark.parametrize(("agents", "services"), [
    ({}, ["plantsvc"]), ({"a": None}, ["a"]), ({"a:b": None}, []), ({"": None}, []),
])
def test_rules_refuse_bad_user_lists(agents: dict[str, str | None],
                                     services: list[str]) -> None:
    with pytest.raises(BusError, match="user names"):
        access_control_rules(agents, services)


def test_router_refuses_rules_without_credentials_file() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "dqpid.services.router", "--listen",
         loopback(free_tcp_port()), *ACL_ARGS], capture_output=True, text=True, timeout=60,
        check=False)
    assert done.returncode == 2 and "--credentials-file" in done.stderr


# --- a router process and client sessions -------------------------------------------------
@dataclass
class Router:
    endpoint: str
    proc: subprocess.Popen[bytes]
    creds: Path

    def config(self, user: str | None, mode: str = "client") -> zenoh.Config:
        password = USERS.get(user or "") if user != "intruder" else "wrong"
        if mode == "peer":
            return zenoh_config("peer", [loopback(free_tcp_port())], [self.endpoint],
                                user=user, password=password)
        return zenoh_config("client", connect=[self.endpoint], user=user, password=password)


StartRouter = Callable[..., Router]


def launch_router(tmp: Path, procs: list[subprocess.Popen[bytes]], *extra: str) -> Router:
    creds = tmp / "credentials.txt"
    creds.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    endpoint = loopback(free_tcp_port())
    log = tmp / f"router{len(procs)}.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "dqpid.services.router", "--run", RUN, "--listen",
             endpoint, "--credentials-file", str(creds), *extra], stderr=out,
            stdout=subprocess.DEVNULL)
    procs.append(proc)
    deadline = time.monotonic() + 30
    while "routing on" not in log.read_text(errors="replace"):
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)
    return Router(endpoint, proc, creds)


def kill_all(procs: list[subprocess.Popen[bytes]]) -> None:
    for proc in procs:
        proc.kill()
        proc.wait(timeout=10)


@pytest.fixture
def start_router(tmp_path: Path) -> Iterator[StartRouter]:
    """`start_router(*extra)`: a router of this test (killed by pid at its end)."""
    procs: list[subprocess.Popen[bytes]] = []
    try:
        yield lambda *extra: launch_router(tmp_path, procs, *extra)
    finally:
        kill_all(procs)


@pytest.fixture(scope="module")
def acl_router(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Router]:
    """One router with ACL_ARGS shared by the tests that only open sessions to it."""
    procs: list[subprocess.Popen[bytes]] = []
    try:
        yield launch_router(tmp_path_factory.mktemp("acl-router"), procs, *ACL_ARGS)
    finally:
        kill_all(procs)


def any_sub(session: zenoh.Session, key: str) -> Subscription[Any]:
    """A subscription that takes every DQPID message type."""
    return Subscription(session, key)


def gains(agent: str = "agent0", plant: str = "plant0", value: float = 1.0) -> GainCommand:
    return GainCommand(agent_id=agent, plant_id=plant, step=0, gains=(value,) * 4, t_ns=0)


def state(tick: int) -> PlantState:
    return PlantState(plant_id="plant0", tick=tick, t_ns=0, wall_t_ns=0, ref=(0.0, 0.0),
                      y_raw=(0.0, 0.0), y_filt=(0.0, 0.0), u=(0.0, 0.0), x_m=0.0, y_m=0.0,
                      z_m=0.0, yaw_rad=0.0, gains=(1.0,) * 4)


def sentinel(service: str, seq: int) -> Lifecycle:
    """A lifecycle report the sender's role may publish ("agent" for agent users bound to
    agent0 or to any agent, a service kind such as "logger" for service users), reliable like
    the message it follows."""
    return Lifecycle(service=service, id=f"{service}0", state="running", detail=f"sentinel {seq}")


def received_until_sentinel(sub: Subscription[Any], marker: Lifecycle,
                            timeout_s: float = 10.0) -> list[Any]:
    """Everything `sub` got before `sentinel` (fails if the sentinel never comes), except
    the router's own heartbeats (its loop beats once a second under the run's keys)."""
    got: list[Any] = []
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        assert left > 0, f"sentinel {marker} never arrived; got {got}"
        with contextlib.suppress(queue.Empty):
            msg = sub.inbox.get(timeout=min(left, 0.1)).message
            if msg == marker:
                return got
            if not (isinstance(msg, Heartbeat) and msg.service == "router"):
                got.append(msg)


def publish_then_sentinel(session: zenoh.Session, key: str, msg: Any, marker: Lifecycle) -> None:
    """Put `msg` on `key`, then `marker` on its lifecycle key, over the same link."""
    with Publisher(session, key) as pub, \
            Publisher(session, topics.lifecycle(RUN, marker.service, marker.id)) as after:
        after.wait_matched(10)
        pub.put(msg)
        after.put(marker)


def publish_state(router: Router, msg: PlantState) -> None:
    """Publish `msg` as the plant user once a remote subscriber (through the router) matches;
    the session has no subscriber of its own, which would match at once."""
    with open_session(router.config("plantsvc")) as plant, \
            Publisher(plant, topics.plant_state(RUN, "plant0")) as pub:
        assert pub.wait_matched(10)
        pub.put(msg)


def test_no_credentials_no_session(acl_router: Router) -> None:
    router = acl_router
    for user in (None, "intruder"):  # none at all, or a known name with a wrong password
        with pytest.raises(BusError, match="cannot open Zenoh session"), \
                open_session(router.config(user)):
            pass


def test_peer_without_credentials_gets_nothing_through(acl_router: Router) -> None:
    router = acl_router
    with open_session(router.config("plantsvc")) as plant, \
            open_session(router.config(None, mode="peer")) as anon, \
            any_sub(plant, topics.everything(RUN)) as at_plant, \
            any_sub(anon, topics.plant_state(RUN, "plant0")) as at_anon, \
            Publisher(anon, topics.agent_gains(RUN, "agent0")) as anon_gains, \
            Publisher(plant, topics.plant_state(RUN, "plant0")) as states:
        anon_gains.put(gains())
        states.put(state(1))
        time.sleep(GRACE_S)
        assert at_anon.inbox.empty()
        assert all(not isinstance(d.message, GainCommand) for d in at_plant.inbox.drain())


def acl_file(tmp_path: Path) -> list[str]:
    """The same rules as ACL_ARGS, hand-written as a JSON5 file for `--acl FILE`."""
    rules = access_control_rules({"learner": "agent0", "fleet": None}, ["plantsvc", "watcher"])
    path = tmp_path / "acl.json5"
    path.write_text("// Zenoh access_control block, JSON5\n" + json.dumps(rules, indent=2))
    return ["--acl", str(path)]


def test_router_refuses_acl_file_and_flags_together(tmp_path: Path) -> None:
    creds = tmp_path / "credentials.txt"
    creds.write_text("learner:l-pw\n")
    done = subprocess.run(
        [sys.executable, "-m", "dqpid.services.router", "--listen", loopback(free_tcp_port()),
         "--credentials-file", str(creds), *acl_file(tmp_path), *ACL_ARGS],
        capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2 and "not both" in done.stderr, done.stderr


@pytest.mark.parametrize("source", ["flags", "file"])
def test_service_user_reads_state_but_cannot_command(start_router: StartRouter, tmp_path: Path,
                                                     source: str) -> None:
    router = start_router(*(ACL_ARGS if source == "flags" else acl_file(tmp_path)))
    with open_session(router.config("plantsvc")) as plant, \
            open_session(router.config("watcher")) as watcher, \
            any_sub(plant, topics.everything(RUN)) as at_plant, \
            Subscription(watcher, topics.plant_state(RUN, "plant0"), PlantState) as at_watcher:
        publish_state(router, state(7))
        assert at_watcher.inbox.get(timeout=10).message == state(7)  # a service user reads
        publish_then_sentinel(watcher, topics.agent_gains(RUN, "agent0"), gains(),
                              sentinel("logger", 1))
        before = received_until_sentinel(at_plant, sentinel("logger", 1))
        assert not any(isinstance(m, GainCommand) for m in before), before


@pytest.mark.parametrize(("user", "agent", "delivered"), [
    ("learner", "agent0", True), ("learner", "agent1", False), ("fleet", "agent1", True),
])
def test_agent_users_command_only_their_agents(acl_router: Router, user: str,
                                               agent: str, delivered: bool) -> None:
    router = acl_router
    with open_session(router.config("plantsvc")) as plant, \
            open_session(router.config(user)) as learner, \
            any_sub(plant, topics.everything(RUN)) as at_plant:
        publish_then_sentinel(learner, topics.agent_gains(RUN, agent), gains(agent),
                              sentinel("agent", 1))
        before = received_until_sentinel(at_plant, sentinel("agent", 1))
        assert before == ([gains(agent)] if delivered else []), before


def control(action: str = "stop") -> RunControl:
    return RunControl(action=action, run_id=RUN)


def test_agent_users_cannot_stop_the_run_or_fake_plant_data(acl_router: Router) -> None:
    router = acl_router
    with open_session(router.config("plantsvc")) as plant, \
            open_session(router.config("learner")) as learner, \
            any_sub(plant, topics.everything(RUN)) as at_plant:
        for key, msg in ((topics.control(RUN), control()),
                         (topics.plant_state(RUN, "plant0"), state(9))):
            publish_then_sentinel(learner, key, msg, sentinel("agent", 2))
            before = received_until_sentinel(at_plant, sentinel("agent", 2))
            assert before == [], (key, before)


def test_a_supervisor_user_alone_starts_and_stops_the_run(start_router: StartRouter) -> None:
    router = start_router(*ACL_ARGS, "--supervisor-user", "boss")
    with open_session(router.config("plantsvc")) as plant, \
            open_session(router.config("watcher")) as watcher, \
            open_session(router.config("boss")) as boss, \
            any_sub(plant, topics.everything(RUN)) as at_plant:
        publish_then_sentinel(watcher, topics.control(RUN), control(), sentinel("logger", 3))
        assert received_until_sentinel(at_plant, sentinel("logger", 3)) == []
        # The supervisor user publishes no lifecycle: its own stop is the sentinel of its start.
        with Publisher(boss, topics.control(RUN)) as run_control:
            assert run_control.wait_matched(10)
            run_control.put(control("start"))
            run_control.put(control("stop"))
        got = []
        while not got or got[-1] != control("stop"):
            got.append(at_plant.inbox.get(timeout=10).message)
        assert got == [control("start"), control("stop")]
        # A service user's lifecycle under another service kind (an agent's) is refused.
        publish_then_sentinel(watcher, topics.lifecycle(RUN, "agent", "agent0"),
                              sentinel("agent", 5), sentinel("logger", 6))
        assert received_until_sentinel(at_plant, sentinel("logger", 6)) == []


def answer_samples(session: zenoh.Session, stop: threading.Event) -> threading.Thread:
    """A queryable on every agent's replay/sample key in `session` answering every request on
    its own key, until `stop`."""
    queryable = session.declare_queryable(topics.replay_sample_all(RUN),
                                          zenoh.handlers.FifoChannel(16))
    channel = queryable.handler  # wait in the handler: undeclaring happens on this thread

    def serve() -> None:
        while not stop.is_set():
            query = channel.try_recv()
            if query is None:
                time.sleep(0.01)
                continue
            query.reply(str(query.key_expr), encode_message(
                SampleReply(learner_id="agent0", transitions=(), stored=0)))
            query.drop()
        queryable.undeclare()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return thread


def ask_replay(router: Router, answering_user: str, asking_user: str, ask: SampleRequest,
               answered: bool) -> None:
    """`asking_user` queries the replay key of `ask`'s learner, which a queryable of
    `answering_user` serves: answered, or refused on the way (no service took it)."""
    with open_session(router.config(answering_user)) as answering, \
            open_session(router.config(asking_user)) as asking:
        stop = threading.Event()
        thread = answer_samples(answering, stop)
        try:
            time.sleep(GRACE_S)  # the declaration reaches the router, or is refused there
            key = topics.replay_sample(RUN, ask.learner_id)
            if answered:
                assert request(asking, key, ask, SampleReply, timeout_s=10).stored == 0
            else:
                with pytest.raises(BusError, match="no service took it"):
                    request(asking, key, ask, SampleReply, timeout_s=2)
        finally:
            stop.set()
            thread.join(timeout=10)


@pytest.mark.parametrize(("user", "answered"), [("learner", False), ("watcher", True)])
def test_only_service_users_answer_replay_queries(acl_router: Router, user: str,
                                                  answered: bool) -> None:
    ask_replay(acl_router, user, "learner", SampleRequest(learner_id="agent0", n=1, seed=0),
               answered)


@pytest.mark.parametrize(("user", "agent", "answered"), [
    ("learner", "agent0", True), ("learner", "agent1", False), ("fleet", "agent1", True),
    ("plantsvc", "agent0", False),
])
def test_an_agent_user_stores_in_replay_only_in_its_own_name(
    acl_router: Router, user: str, agent: str, answered: bool,
) -> None:
    """A replay query stores transitions in its key's name: only that agent's user may send it
    (a user bound to any agent may send any agent's; a service user none)."""
    ask = SampleRequest(learner_id=agent, n=0, seed=0,
                        store=(example_transition(0, source=agent),))
    ask_replay(acl_router, "watcher", user, ask, answered)


def test_an_agent_user_declares_only_its_own_liveliness(acl_router: Router) -> None:
    router = acl_router
    with open_session(router.config("plantsvc")) as plant, \
            LivelinessWatch(plant, topics.alive_all(RUN)) as watch, \
            open_session(router.config("learner")) as learner, \
            declare_alive(learner, RUN, "plant", "plant9"), \
            declare_alive(learner, RUN, "agent", "agent0"):
        mine = topics.alive(RUN, "agent", "agent0")
        assert watch.wait_for([mine], 10) == frozenset()
        time.sleep(GRACE_S)
        assert topics.alive(RUN, "plant", "plant9") not in watch.alive()


def test_unlisted_user_gets_nothing(acl_router: Router) -> None:
    router = acl_router
    with open_session(router.config("plantsvc")) as plant, \
            open_session(router.config("watcher")) as watcher, \
            open_session(router.config("stranger")) as stranger, \
            any_sub(watcher, topics.everything(RUN)) as at_watcher, \
            any_sub(plant, topics.everything(RUN)) as at_plant, \
            any_sub(stranger, topics.plant_state(RUN, "plant0")) as at_stranger, \
            Publisher(stranger, topics.agent_gains(RUN, "agent0")) as stranger_gains:
        publish_state(router, state(3))
        assert at_watcher.inbox.get(timeout=10).message == state(3)
        stranger_gains.put(gains())
        time.sleep(GRACE_S)
        assert at_stranger.inbox.empty()
        assert all(not isinstance(d.message, GainCommand) for d in at_plant.inbox.drain())


# --- the real plant service behind the router ---------------------------------------------
PLANT_TOML = """
name = "acl-plant"
seed = 5
steps = 5
[plant]
kind = "husky"
[setpoint]
v_x = 0.4
w_z = -0.2
"""


@pytest.mark.parametrize(("user", "acl", "steps_run"), [
    ("learner", True, 1), ("watcher", True, 0), ("watcher", False, 1),
], ids=["agent-user", "service-user", "service-user-no-acl"])
def test_plant_service_obeys_only_agent_users(start_router: StartRouter, tmp_path: Path,
                                              user: str, acl: bool, steps_run: int) -> None:
    router = start_router(*(ACL_ARGS if acl else []))
    scenario = tmp_path / "plant.toml"
    scenario.write_text(PLANT_TOML)
    env = {**os.environ, "DQPID_ZENOH_USER": "plantsvc", "DQPID_ZENOH_PASSWORD": "p-pw"}
    with open_session(router.config("watcher")) as supervisor, \
            Subscription(supervisor, topics.lifecycle_all(RUN), Lifecycle) as lifecycles, \
            Subscription(supervisor, topics.plant_step(RUN, "plant0"), StepResult) as results, \
            Subscription(supervisor, topics.plant_state(RUN, "plant0"), PlantState) as states, \
            Publisher(supervisor, topics.control(RUN)) as control:
        plant = subprocess.Popen(
            [sys.executable, "-m", "dqpid.services.plant", "--run", RUN, "--scenario",
             str(scenario), "--mode", "client", "--connect", router.endpoint],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_lifecycle(lifecycles, "ready")
            control.put(RunControl(action="start", run_id=RUN))
            assert results.inbox.get(timeout=20).message.step == 0
            with open_session(router.config(user)) as sender, \
                    Publisher(sender, topics.agent_gains(RUN, "agent0")) as cmd:
                assert cmd.wait_matched(10)
                cmd.put(GainCommand(agent_id="agent0", plant_id="plant0", step=0,
                                    gains=(0.25, 0.5, 0.75, 1.0), t_ns=0))
                # The sender's link delivers what its role may publish after the command, so a
                # step that does not run was filtered, not lost with the link.
                marker = sentinel("agent" if user == "learner" else "logger", 9)
                with Publisher(sender, topics.lifecycle(RUN, marker.service, marker.id)) as after:
                    after.put(marker)
                    deadline = time.monotonic() + 10
                    while lifecycles.inbox.get(timeout=max(0.0, deadline - time.monotonic())
                                               ).message != marker:
                        pass
                # The plant's two subscriptions may hand it a later stop first, so the stop
                # waits for the step (or, where none is expected, for GRACE_S).
                with contextlib.suppress(queue.Empty):
                    ran = results.inbox.get(timeout=10 if steps_run else GRACE_S).message
                    assert ran.step == 1
                control.put(RunControl(action="stop", run_id=RUN))  # the supervisor's
                final = json.loads(wait_lifecycle(lifecycles, "stopped").detail)
            assert plant.wait(timeout=20) == 0
        finally:
            plant.kill()
            plant.wait(timeout=10)
        assert final["counters"]["steps"] == steps_run, final
        applied = {tuple(d.message.gains) for d in states.inbox.drain()}
        assert applied == ({(0.25, 0.5, 0.75, 1.0)} if steps_run else set())


def wait_lifecycle(sub: Subscription[Lifecycle], state_name: str,
                   timeout_s: float = 30.0) -> Lifecycle:
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        assert left > 0, f"no plant {state_name!r} lifecycle within {timeout_s} s"
        with contextlib.suppress(queue.Empty):
            msg = sub.inbox.get(timeout=min(left, 0.1)).message
            if msg.service == "plant" and msg.state == state_name:
                return msg
