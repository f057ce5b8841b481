"""Thin helpers over Zenoh 1.x: config, sessions, publishers, subscriptions, queries, liveliness.

Invariants:
- A session is only opened as a context manager (`with open_session(cfg) as session:`): an
  unclosed Zenoh session keeps the interpreter from exiting.
- Multicast scouting is off unless asked for; peers find each other through explicit endpoints
  (loopback in tests), so parallel test runs on one machine never discover each other.
- Publishers take congestion control, reliability and payload type from the topic table
  (`dqpid.topics`): BLOCK + reliable for everything that must arrive, since Zenoh's default
  DROP lost 35-46 % of a fast stream here.
- Callbacks run on Zenoh's threads and only hand the raw sample to an `Inbox` and wake the loop
  (never block, never call Zenoh, never decode); high-rate streams skip callbacks altogether
  and wait in Zenoh's channels, and the one key a lockstep loop waits on is waited in directly
  (its channel's blocking receive; a bell thread, never a callback, ends that wait for the
  other sources and for timeouts). The loop decodes and validates what it takes, and counts
  rejected payloads by reason in a `RejectCounter` instead of raising.
- Nothing is sent `express` (unbatched): measured here, an express put blocked its caller for
  about 0.5 ms in a lockstep run (distributed/in-process 1.56 against 1.36 without) and
  lengthened the replay query's tail.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import random
import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, Literal, Protocol, TypeVar

import msgspec
import zenoh

from dqpid import topics
from dqpid.errors import BusError, MessageError
from dqpid.schemas.messages import (
    TYPES_BY_TAG,
    EncodedSampleReply,
    Message,
    decode_message,
    encode_message,
)

M = TypeVar("M", bound=msgspec.Struct)
ENCODING = "application/msgpack"
_CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}
_RELIABILITY = {"reliable": zenoh.Reliability.RELIABLE,
                "best_effort": zenoh.Reliability.BEST_EFFORT}


# Where services and the supervisor read Zenoh credentials when no --user/--password is given
# (a password on a command line is visible to every local user in `ps`). Zenoh's usrpwd is
# all-or-nothing per link: a session with credentials only links to listeners that check them
# (a credentials file), and such a listener refuses sessions without. So every session of a
# secured host gets all three.
USER_ENV = "DQPID_ZENOH_USER"
PASSWORD_ENV = "DQPID_ZENOH_PASSWORD"
CREDENTIALS_FILE_ENV = "DQPID_ZENOH_CREDENTIALS_FILE"


# TLS for `tls/` endpoints, read the same way (a supervisor's children inherit them).
TLS_CA_ENV = "DQPID_TLS_CA"
TLS_CERT_ENV = "DQPID_TLS_CERT"
TLS_KEY_ENV = "DQPID_TLS_KEY"
TLS_MUTUAL_ENV = "DQPID_TLS_MUTUAL"


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for Zenoh's `tls/` links (plain `tcp/` links ignore them).

    `ca` verifies the other side's certificate (and its name: a connect endpoint must name a
    host or address the certificate lists). `cert` and `key` are this session's own: a `tls/`
    listener needs them. With `mutual` both sides show a certificate: a listener refuses a
    session without one signed by `ca`, and a connecting session shows its own.
    """

    ca: str | None = None
    cert: str | None = None
    key: str | None = None
    mutual: bool = False

    def check(self) -> None:
        """BusError naming the first file that cannot be read or the setting that is missing."""
        if (self.cert is None) != (self.key is None):
            raise BusError("TLS: give both a certificate and its private key, or neither")
        if self.mutual and (self.ca is None or self.cert is None):
            raise BusError("mutual TLS needs a CA to check the other side and this side's "
                           "certificate and key")
        for what, path in (("CA certificate", self.ca), ("certificate", self.cert),
                           ("private key", self.key)):
            if path is not None and not (os.path.isfile(path) and os.access(path, os.R_OK)):
                raise BusError(f"TLS {what} {path}: not a readable file")

    def settings(self) -> dict[str, Any]:
        """Zenoh's `transport/link/tls` keys for these files."""
        out: dict[str, Any] = {}
        if self.ca is not None:
            out["root_ca_certificate"] = self.ca
        if self.cert is not None and self.key is not None:
            out.update(listen_certificate=self.cert, listen_private_key=self.key)
            if self.mutual:
                out.update(connect_certificate=self.cert, connect_private_key=self.key)
        if self.mutual:
            out["enable_mtls"] = True
        return out


_FLAGS = {"": False, "0": False, "false": False, "no": False, "1": True, "true": True,
          "yes": True}


def env_tls() -> TlsFiles | None:
    """TlsFiles from $DQPID_TLS_CA / _CERT / _KEY / _MUTUAL (None when none is set)."""
    ca, cert, key = (os.environ.get(k) or None for k in (TLS_CA_ENV, TLS_CERT_ENV, TLS_KEY_ENV))
    flag = os.environ.get(TLS_MUTUAL_ENV, "").strip().lower()
    if flag not in _FLAGS:
        raise BusError(f"${TLS_MUTUAL_ENV} must be one of {sorted(set(_FLAGS) - {''})}, "
                       f"got {flag!r}")
    mutual = _FLAGS[flag]
    if ca is None and cert is None and key is None and not mutual:
        return None
    return TlsFiles(ca, cert, key, mutual)


def env_credentials() -> tuple[str | None, str | None]:
    """(user, password) from $DQPID_ZENOH_USER / $DQPID_ZENOH_PASSWORD (None when unset)."""
    return os.environ.get(USER_ENV) or None, os.environ.get(PASSWORD_ENV) or None


def env_credentials_file() -> str | None:
    """$DQPID_ZENOH_CREDENTIALS_FILE: the usrpwd dictionary a listening session checks."""
    return os.environ.get(CREDENTIALS_FILE_ENV) or None


def zenoh_config(
    mode: Literal["peer", "client", "router"] = "peer",
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    *,
    multicast_scouting: bool = False,
    user: str | None = None,
    password: str | None = None,
    credentials_file: str | None = None,
    access_control: Mapping[str, Any] | str | None = None,
    tls: TlsFiles | None = None,
) -> zenoh.Config:
    """A Zenoh config with explicit endpoints (e.g. "tcp/127.0.0.1:7447", "tls/host:7447").

    user/password authenticate this session to its peers (usrpwd); a listening side checks
    incoming peers against `credentials_file` (lines "user:password") and refuses every
    session without valid credentials. `access_control` is Zenoh's `access_control` block (a
    mapping, e.g. from `access_control_rules`, or JSON5 text): on a router it filters what the
    sessions that reach the run through it may publish, subscribe and query. `tls` holds the
    certificates of `tls/` endpoints (encrypted links; see TlsFiles).
    """
    if (user is None) != (password is None):
        raise BusError("zenoh_config: give both user and password, or neither")
    listen, connect = list(listen), list(connect)
    if tls is not None:
        tls.check()
    if any(e.startswith("tls/") for e in listen) and (tls is None or tls.cert is None):
        raise BusError("a tls/ listener needs a certificate and its private key "
                       "(--tls-cert/--tls-key or $DQPID_TLS_CERT/$DQPID_TLS_KEY)")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    for key, endpoints in (("listen/endpoints", listen), ("connect/endpoints", connect)):
        try:
            cfg.insert_json5(key, json.dumps(endpoints))
        except zenoh.ZError as exc:  # Zenoh parses every endpoint here
            raise BusError(f"not a Zenoh endpoint among {endpoints} (expected "
                           f"<protocol>/<address>, e.g. tcp/127.0.0.1:7447)") from exc
    cfg.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    if credentials_file is not None:
        cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(credentials_file))
    for key, value in (tls.settings() if tls is not None else {}).items():
        cfg.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    if access_control is not None:
        text = access_control if isinstance(access_control, str) else json.dumps(access_control)
        try:
            cfg.insert_json5("access_control", text)
        except zenoh.ZError as exc:  # Zenoh checks every key and value of the block here
            raise BusError(f"invalid access_control block: {exc}") from exc
    return cfg


# Zenoh 1.x ACL message names. What any listed session may do anywhere in the run (both ways):
# subscribe and query, for data and liveliness.
_OBSERVE = ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query")
# What the router may hand any listed session (egress): samples, replies, the declarations.
_DELIVER = ("put", "reply", "declare_queryable", "liveliness_token")
# What only the role that answers a query may send the router (ingress).
_ANSWER = ("declare_queryable", "reply")


def access_control_rules(
    agents: Mapping[str, str | None], services: Iterable[str] = (), *,
    supervisors: Iterable[str] = (), run: str | None = None,
) -> dict[str, Any]:
    """A Zenoh `access_control` block for a router: each user publishes only what its role
    publishes in the topic table (`dqpid.topics`).

    `agents` maps a user name to the agent id it may act as (None: any agent's): it may publish
    that agent's gain commands and status, its own lifecycle and heartbeat, and replay inserts
    (never plant data, the run's control or metadata), and declare that agent's liveliness
    token. `services` are the other services' user names (plant, replay, logger, router): the
    plant data, replay stats and their own lifecycles, the replay's queryable and its replies,
    and their liveliness tokens. `supervisors`, if given, are the only users that may publish
    the run's control (start/stop) and metadata and declare the supervisor's token, which the
    services then may not; without them the services' users may (a supervisor that shares
    their user). Everyone listed may subscribe and query anywhere under `dqpid/`. Anything
    else, and every session whose user is not listed, is denied (default_permission "deny").
    `run` limits the rules to one run id (default: every run). Only traffic that crosses the
    router is filtered: sessions must reach each other through it (client mode, or peers whose
    own endpoints the others cannot reach).
    """
    services, supervisors = tuple(services), tuple(supervisors)
    users = [*agents, *services, *supervisors]
    if not agents or len(set(users)) != len(users) or not all(_user_ok(u) for u in users):
        raise BusError(f"access_control_rules: need at least one agent user and distinct, "
                       f"non-empty user names without ':', got agents {sorted(agents)}, "
                       f"services {sorted(services)}, supervisors {sorted(supervisors)}")
    fixed = {} if run is None else {"run": run}
    everything = topics.everything(topics.check_id(run, "run id") if run else None)
    pubsub = [spec for spec in topics.TOPICS if spec.kind == "pubsub"]
    run_wide = [s for s in pubsub if s.publisher == "supervisor"]  # control, meta
    per_service = (topics.LIFECYCLE, topics.HEARTBEAT)  # keyed by service kind and id
    by_services = [s for s in pubsub if s.publisher not in ("agent", "any")
                   and not (supervisors and s in run_wide)]
    own_kinds = [k for k in topics.SERVICE_KINDS if k != "agent"]
    token_kinds = own_kinds if supervisors else [*own_kinds, topics.SUPERVISOR_KIND]
    rules: list[dict[str, Any]] = [
        _rule("dqpid-observe", _OBSERVE, ["ingress", "egress"], [everything]),
        _rule("dqpid-deliver", _DELIVER, ["egress"], [everything]),
        _rule("dqpid-publish", ["put"], ["ingress"], [
            *(topics.wildcard(spec, **fixed) for spec in by_services),
            *(topics.wildcard(spec, **fixed, service=kind)
              for spec in per_service for kind in own_kinds)]),
        _rule("dqpid-answer", _ANSWER, ["ingress"],
              [topics.wildcard(topics.REPLAY_SAMPLE, **fixed)]),
        _rule("dqpid-alive", ["liveliness_token"], ["ingress"],
              [topics.wildcard(topics.ALIVE, **fixed, service=kind) for kind in token_kinds]),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    base = ["dqpid-observe", "dqpid-deliver"]
    for i, (user, agent_id) in enumerate(agents.items()):
        own = fixed if agent_id is None else {**fixed, "agent": agent_id}
        me = {**fixed, "service": "agent", **({} if agent_id is None else {"id": agent_id})}
        rules.append(_rule(f"dqpid-agent-{i}", ["put"], ["ingress"], [
            topics.wildcard(topics.AGENT_GAINS, **own),
            topics.wildcard(topics.AGENT_STATUS, **own),
            topics.wildcard(topics.REPLAY_INSERT, **own),
            topics.wildcard(topics.LIFECYCLE, **me),
            topics.wildcard(topics.HEARTBEAT, **me),
        ]))
        rules.append(_rule(f"dqpid-agent-{i}-alive", ["liveliness_token"], ["ingress"],
                           [topics.wildcard(topics.ALIVE, **me)]))
        subjects.append({"id": f"dqpid-agent-{i}", "usernames": [user]})
        policies.append({"id": f"dqpid-agent-{i}", "subjects": [f"dqpid-agent-{i}"],
                         "rules": [*base, f"dqpid-agent-{i}", f"dqpid-agent-{i}-alive"]})
    if services:
        subjects.append({"id": "dqpid-services", "usernames": list(services)})
        policies.append({"id": "dqpid-services", "subjects": ["dqpid-services"],
                         "rules": [*base, "dqpid-publish", "dqpid-answer", "dqpid-alive"]})
    if supervisors:
        rules.append(_rule("dqpid-supervise", ["put"], ["ingress"], [
            topics.wildcard(spec, **fixed) for spec in run_wide]))
        rules.append(_rule("dqpid-supervise-alive", ["liveliness_token"], ["ingress"], [
            topics.wildcard(topics.ALIVE, **fixed, service=topics.SUPERVISOR_KIND)]))
        subjects.append({"id": "dqpid-supervisors", "usernames": list(supervisors)})
        policies.append({"id": "dqpid-supervisors", "subjects": ["dqpid-supervisors"],
                         "rules": [*base, "dqpid-supervise", "dqpid-supervise-alive"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _rule(rid: str, messages: Iterable[str], flows: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "messages": list(messages), "flows": flows,
            "key_exprs": keys}


def _user_ok(user: str) -> bool:
    return bool(user) and ":" not in user and user.strip() == user


@contextmanager
def open_session(cfg: zenoh.Config) -> Iterator[zenoh.Session]:
    """Open a session that is closed on every exit path (a failure to open is a BusError)."""
    opened = False
    try:
        with zenoh.open(cfg) as session:
            opened = True
            yield session
    except zenoh.ZError as exc:
        if opened:
            raise
        raise BusError(f"cannot open Zenoh session: {zenoh_message(exc)}") from exc


def zenoh_message(exc: Exception) -> str:
    """Zenoh's error text without the Rust source location, with a hint where one helps."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?(?=\]?\s*$)", "", str(exc).strip())
    if "Unable to connect" in text:
        text += (" (is a Zenoh router or peer listening there, and reachable from here? A "
                 "router must be up before the sessions that connect to it)")
    return text


_PORT_RANGE_FILE = "/proc/sys/net/ipv4/ip_local_port_range"
_LISTEN_PORTS = 12_000  # how many ports below the ephemeral range free_tcp_port picks from


def _ephemeral_low() -> int:
    """The lowest port the kernel hands out to outgoing connections and bind(0)."""
    try:
        with open(_PORT_RANGE_FILE, encoding="ascii") as f:
            return max(int(f.read().split()[0]), 1024 + _LISTEN_PORTS)
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for tests and local runs).

    Picked at random below the ephemeral range: a port from bind(0) comes from the range every
    outgoing connection draws from, and one of those took it before the service that was to
    listen there could (seen as "Address already in use" in a busy test run).
    """
    low = _ephemeral_low()
    draw = random.Random(os.urandom(8))
    for _ in range(100):
        port = draw.randrange(low - _LISTEN_PORTS, low)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # all taken: any free one
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback(port: int) -> str:
    """The loopback TCP endpoint for `port`."""
    return f"tcp/127.0.0.1:{port}"


def _undeclare(entity: Any) -> None:
    # Zenoh's stubs leave undeclare()/drop() unannotated; calling them through Any keeps mypy
    # strict elsewhere.
    entity.undeclare()


def _drop(query: Any) -> None:
    query.drop()


def publisher_matched(publisher: Any) -> bool:
    """Whether a Zenoh publisher has a matching subscriber now."""
    # zenoh 1.10 returns a MatchingStatus object here (always truthy), not the bool its stub says.
    return bool(publisher.matching_status.matching)


class RejectCounter:
    """Thread-safe counts of rejected payloads by reason (MessageError reasons)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}

    def add(self, reason: str, n: int = 1) -> None:
        with self._lock:
            self._counts[reason] = self._counts.get(reason, 0) + n

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())


class Publisher:
    """Publishes messages on one key with the QoS and payload type the topic table gives it."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        spec, _ = topics.match(key)
        if spec.kind != "pubsub":
            raise BusError(f"{key!r} is a {spec.kind} key, not a publish/subscribe topic")
        self.key = key
        self._payload = TYPES_BY_TAG[spec.payload]
        self._pub = session.declare_publisher(
            key, encoding=zenoh.Encoding(ENCODING), congestion_control=_CONGESTION[spec.congestion],
            reliability=_RELIABILITY[spec.reliability],
        )

    @property
    def congestion_control(self) -> zenoh.CongestionControl:
        return self._pub.congestion_control

    def put(self, msg: Message) -> None:
        if type(msg) is not self._payload:
            raise BusError(f"{self.key} carries {self._payload.__name__}, "
                           f"not {type(msg).__name__}")
        self._pub.put(encode_message(msg))

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait until a subscriber matches this key (True) or the timeout passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not publisher_matched(self._pub):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def close(self) -> None:
        _undeclare(self._pub)

    def __enter__(self) -> Publisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True, slots=True)
class Delivery(Generic[M]):
    """A validated message as the service loop took it from its inbox."""

    key: str
    message: M
    received_wall_ns: int


# What a source's poll (or a pushed sample's conversion) returns for a sample it consumed but
# rejected, or a non-PUT sample: the inbox goes on without waiting.
_SKIP: Any = object()
Poll = Callable[[], Any]  # returns an item, _SKIP, or None when the source is empty
Convert = Callable[[Any], Any]  # a pushed Zenoh sample or query -> an item or _SKIP

# Polling streams: after a pass that found nothing the loop sleeps, doubling from NAP_MIN_S up
# to NAP_ACTIVE_S while items came within ACTIVE_S, else up to NAP_IDLE_S (an idle loop wakes
# a few hundred times a second, a fraction of a percent of a core). A pushed sample wakes the
# loop at once whatever the nap.
NAP_MIN_S = 20e-6
NAP_ACTIVE_S = 200e-6
NAP_IDLE_S = 2e-3
ACTIVE_S = 0.05
STREAM_BURST = 32  # samples taken from one stream per pass: fewer passes, still fair
CHANNEL_CAPACITY = 1 << 16  # samples a stream buffers before Zenoh holds back (BLOCK) its sender
BELL_JOIN_S = 1.0  # how long closing a blocking source waits for its bell thread
WAKE = b"dqpid/inbox-bell"  # attachment of the session-local sample that ends a blocking wait


class Blocking(Protocol):
    """A source the loop can wait in: `poll` never waits, `block` waits until an item (or the
    bell's `_SKIP`), `ring` makes a waiting `block` return. Items are as for `Poll`."""

    def poll(self) -> Any: ...

    def block(self) -> Any: ...

    def ring(self) -> None: ...


class Inbox:
    """Where a service loop receives everything its subscriptions and queryables deliver.

    Two kinds of sources, chosen per subscription:
    - pushed (the default, for the lockstep exchange, control, queries): Zenoh's thread runs a
      callback that only appends the raw sample and wakes the loop, so a waiting loop answers
      within a thread wake-up;
    - streamed (`stream=True`, for high-rate keys: PlantStates into the logger, replay inserts):
      samples wait in Zenoh's bounded channel on the Rust side and no Python runs on Zenoh's
      thread. A callback must take the GIL for every sample and competes with the loop for it:
      on this machine that halved a stream's throughput. The loop polls the channels.
    Either way samples are decoded and validated in the loop's thread as it takes them
    (rejections are counted by the source, never raised), the sources take turns so a flood on
    one does not starve another, and each source's order is kept. It mimics `queue.Queue`
    (`get`, `get_nowait`, `empty`, raising `queue.Empty`), so a loop waits on one object.

    A third kind, for the one key a lockstep loop waits on (the plant's GainCommands, the
    agent's StepResults): a blocking source (`attach_blocking`). The loop waits inside Zenoh's
    channel, so a sample costs one thread wake-up and no Python on Zenoh's thread; measured
    here a callback and a Condition cost about 0.1 ms more per hop. The loop cannot wait on
    two things at once, so a bell thread makes the blocking wait return (`ring`) when a pushed
    sample arrives or the timeout passes. An inbox has at most one blocking source and then no
    streams (the bell would have to poll them).

    One consumer: call get/get_nowait/empty/drain from one thread (callbacks may push from any).
    """

    def __init__(self) -> None:
        self._streams: tuple[Poll, ...] = ()  # replaced, never mutated: safe to iterate
        self._pushed: deque[tuple[Convert, Any]] = deque()
        self._wake = threading.Condition(threading.Lock())
        self._held: deque[Any] = deque()
        self._turn = 0
        self._last_item = time.monotonic()
        self._blocking: Blocking | None = None
        self._bell: threading.Thread | None = None
        # While the loop waits in the blocking source: the monotonic time at which the bell
        # must ring (math.inf: only for a pushed sample); None while it does not wait there.
        self._waiting_until: float | None = None
        # When the bell thread wakes by itself (math.inf: only when notified).
        self._bell_until = math.inf

    def attach(self, poll: Poll) -> None:
        """Poll `poll` for items (a streamed source)."""
        if self._blocking is not None:
            raise BusError("an Inbox with a blocking source takes no streams")
        self._streams = (*self._streams, poll)

    def detach(self, poll: Poll) -> None:
        self._streams = tuple(p for p in self._streams if p != poll)  # bound methods: ==

    def attach_blocking(self, source: Blocking) -> None:
        """Wait in `source` (see the class docstring); starts the bell thread."""
        if self._blocking is not None or self._streams:
            raise BusError("an Inbox takes one blocking source and then no streams")
        self._blocking = source
        self._streams = (source.poll,)
        self._bell = threading.Thread(target=self._ring_when_due, args=(source,),
                                      name="dqpid-inbox-bell", daemon=True)
        self._bell.start()

    def detach_blocking(self, source: Blocking) -> None:
        """Stop waiting in `source` and stop the bell (call it from the loop's thread)."""
        with self._wake:
            if self._blocking is not source:
                return
            self._blocking = None
            self._streams = ()
            self._wake.notify_all()
        bell, self._bell = self._bell, None
        if bell is not None and bell is not threading.current_thread():
            bell.join(timeout=BELL_JOIN_S)

    def _ring_when_due(self, source: Blocking) -> None:
        """The bell thread: ring once per wait, when a pushed sample came or time is up.

        It sleeps until the deadline of the last wait it saw (or was told of), even after that
        wait ended, and a new wait whose deadline is no earlier does not wake it: it reads the
        new deadline when it wakes. A loop that waits with the same timeout each pass therefore
        wakes this thread about once per timeout, not once per wait (each wake-up is one more thread
        competing for a vCPU and the GIL right when the loop's sample arrives).
        """
        while True:
            with self._wake:
                while True:
                    if self._blocking is not source:
                        return
                    until = self._waiting_until
                    now = time.monotonic()
                    if until is not None and (self._pushed or now >= until):
                        self._waiting_until = None
                        break
                    if until is None:  # the loop is busy: keep the old wake-up if still ahead
                        until = self._bell_until if self._bell_until > now else math.inf
                    self._bell_until = until
                    if until == math.inf:
                        self._wake.wait()
                    else:
                        self._wake.wait(until - now)
            source.ring()  # outside the lock: callbacks must never wait for the bell

    def push(self, convert: Convert, raw: Any) -> None:
        """From a callback on any thread: `raw` arrived; the loop converts it when it takes it."""
        with self._wake:
            self._pushed.append((convert, raw))
            self._wake.notify()  # the waiting loop, or the bell if it waits in a blocking source

    def _take(self) -> bool:
        """Move a burst of what has arrived (pushed first, then each stream) to `_held`."""
        came = False
        pushed = self._pushed
        for _ in range(STREAM_BURST):  # pushed sources are the latency-critical ones: first
            if not pushed:
                break
            convert, raw = pushed.popleft()
            came = True
            item = convert(raw)
            if item is not _SKIP:
                self._held.append(item)
        held = self._held
        streams = self._streams  # a blocking source's poll is one of them
        n = len(streams)
        for i in range(n):
            poll = streams[(self._turn + i) % n]
            for _ in range(STREAM_BURST):
                item = poll()
                if item is None:
                    break
                came = True
                if item is not _SKIP:
                    held.append(item)
        if n:
            self._turn = (self._turn + 1) % n
        if came:
            self._last_item = time.monotonic()
        return came

    def get(self, block: bool = True, timeout: float | None = None) -> Any:
        """The next item; queue.Empty if none came within `timeout` (None: wait for ever)."""
        if not block:
            return self.get_nowait()
        deadline = None if timeout is None else time.monotonic() + timeout
        nap = 0.0
        while True:
            if self._held:
                return self._held.popleft()
            if self._take():
                nap = 0.0
                continue
            now = time.monotonic()
            left = None if deadline is None else deadline - now
            if left is not None and left <= 0:
                raise queue.Empty
            if self._blocking is not None:
                self._wait_blocking(self._blocking, deadline)
                continue
            wait: float | None
            if self._streams:
                cap = NAP_ACTIVE_S if now - self._last_item < ACTIVE_S else NAP_IDLE_S
                nap = min(max(2 * nap, NAP_MIN_S), cap)
                wait = nap if left is None else min(nap, left)
            else:
                wait = left  # only pushed sources: sleep until one wakes us
            with self._wake:
                if not self._pushed:
                    self._wake.wait(wait)

    def _wait_blocking(self, source: Blocking, deadline: float | None) -> None:
        """Wait in the blocking source until it yields or the bell rings (pushed/timeout)."""
        with self._wake:
            if self._pushed:
                return
            until = math.inf if deadline is None else deadline
            self._waiting_until = until
            if until < self._bell_until:  # the bell would wake too late for this wait
                self._bell_until = until  # what it sleeps toward at the latest from now on
                self._wake.notify_all()
        try:
            item = source.block()
        finally:
            with self._wake:
                self._waiting_until = None
        if item is not None and item is not _SKIP:
            self._held.append(item)
            self._last_item = time.monotonic()

    def get_nowait(self) -> Any:
        """The next item already received; queue.Empty if there is none."""
        if self.empty():
            raise queue.Empty
        return self._held.popleft()

    def empty(self) -> bool:
        """True if nothing has been received that `get` has not returned yet."""
        while not self._held and self._take():  # a pass may consume only rejected samples
            pass
        return not self._held

    def drain(self) -> list[Any]:
        """Everything received so far that `get` has not returned yet."""
        while self._take():
            pass
        items = list(self._held)
        self._held.clear()
        return items


class Subscription(Generic[M]):
    """Receives every sample on `key` into `inbox`, decoded and validated there (never raises).

    A malformed sample is counted in `rejects` by reason and skipped. `stream=True` for a
    high-rate key: samples wait in Zenoh's channel (up to `capacity`, then BLOCK publishers
    wait) until the loop polls them, instead of a callback per sample. `wait=True` for the one
    key a lockstep loop waits on: the loop blocks in Zenoh's channel (see `Inbox`).
    """

    def __init__(
        self, session: zenoh.Session, key: str, expected: type[M] | None = None, *,
        inbox: Inbox | None = None, rejects: RejectCounter | None = None,
        stream: bool = False, wait: bool = False, capacity: int = CHANNEL_CAPACITY,
    ) -> None:
        if stream and wait:
            raise BusError("a subscription is streamed or waited in, not both")
        self.key = key
        self.expected = expected
        self.inbox = inbox if inbox is not None else Inbox()
        self.rejects = rejects if rejects is not None else RejectCounter()
        self._stream = stream
        self._waited: _WaitedChannel | None = None
        self._sub: Any  # a channel subscriber (try_recv) or a callback subscriber
        if wait:
            self._waited = _WaitedChannel(session, key, self._convert, self.inbox, capacity)
            self._sub = self._waited.subscriber
            try:
                self.inbox.attach_blocking(self._waited)
            except BusError:
                self._waited.close()
                raise
        elif stream:
            self._sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
            self.inbox.attach(self._poll)
        else:
            inbox_ = self.inbox
            convert = self._convert
            self._sub = session.declare_subscriber(key, lambda s: inbox_.push(convert, s))

    def _poll(self) -> Delivery[M] | None:
        try:
            sample = self._sub.try_recv()
        except zenoh.ZError:  # closed from another thread while the loop looked
            return None
        return None if sample is None else self._convert(sample)

    def _convert(self, sample: zenoh.Sample) -> Delivery[M]:
        if sample.kind != zenoh.SampleKind.PUT:
            return _SKIP
        try:
            msg: Any = decode_message(sample.payload.to_bytes(), self.expected)
        except MessageError as exc:
            self.rejects.add(exc.reason)
            return _SKIP
        return Delivery(str(sample.key_expr), msg, time.time_ns())

    def close(self) -> None:
        if self._waited is not None:
            self.inbox.detach_blocking(self._waited)
            self._waited.close()
            return
        if self._stream:
            self.inbox.detach(self._poll)
        _undeclare(self._sub)

    def __enter__(self) -> Subscription[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _WaitedChannel:
    """A subscription's Zenoh channel as an Inbox's blocking source.

    The bell is a session-local put on the same key (it never leaves this session), marked by
    its attachment so the loop drops it; `ring` runs on the inbox's bell thread, never in a
    Zenoh callback.
    """

    def __init__(self, session: zenoh.Session, key: str, convert: Convert, inbox: Inbox,
                 capacity: int) -> None:
        self._convert, self._inbox = convert, inbox
        self.subscriber: Any = session.declare_subscriber(key,
                                                          zenoh.handlers.FifoChannel(capacity))
        self._bell: Any = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.DROP,
            allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def _item(self, sample: zenoh.Sample) -> Any:
        attachment = sample.attachment
        if attachment is not None and attachment.to_bytes() == WAKE:
            return _SKIP
        return self._convert(sample)

    def poll(self) -> Any:
        try:
            sample = self.subscriber.try_recv()
        except zenoh.ZError:  # closed
            return None
        return None if sample is None else self._item(sample)

    def block(self) -> Any:
        try:
            sample = self.subscriber.recv()
        except zenoh.ZError:  # closed under the loop: wait on the inbox's other sources
            self._inbox.detach_blocking(self)
            return _SKIP
        return self._item(sample)

    def ring(self) -> None:
        with contextlib.suppress(zenoh.ZError):  # closed while ringing
            self._bell.put(b"", attachment=WAKE)

    def close(self) -> None:
        _undeclare(self._bell)
        _undeclare(self.subscriber)


@dataclass(frozen=True, slots=True)
class PendingQuery(Generic[M]):
    """A validated request waiting for the service loop's reply (exactly one reply or decline).

    A request may be held (e.g. until the replay memory holds `min_seq`); the querier waits
    until its own timeout.
    """

    query: zenoh.Query
    reply_key: str
    message: M

    def reply(self, msg: Message | EncodedSampleReply) -> None:
        """Send the one reply and finalize the query (the querier stops waiting)."""
        try:
            self.query.reply(self.reply_key, encode_message(msg), encoding=zenoh.Encoding(ENCODING))
        finally:
            _drop(self.query)

    def decline(self) -> None:
        """Finalize without a reply (e.g. at shutdown); the querier sees "no reply" at once."""
        _drop(self.query)


class QueryServer(Generic[M]):
    """A queryable whose requests are pushed into `inbox`; the loop decodes and answers them.

    A malformed request is counted in `rejects` and finalized at once (the querier is not left
    waiting for its timeout); a valid one becomes a PendingQuery the loop must answer.
    """

    def __init__(
        self, session: zenoh.Session, key: str, expected: type[M], *,
        inbox: Inbox | None = None, rejects: RejectCounter | None = None,
    ) -> None:
        spec, _ = topics.match(key)
        if spec.kind != "query":
            raise BusError(f"{key!r} is a {spec.kind} key, not a queryable")
        self.key = key
        self.expected = expected
        self.inbox = inbox if inbox is not None else Inbox()
        self.rejects = rejects if rejects is not None else RejectCounter()
        inbox_, convert = self.inbox, self._convert
        self._queryable = session.declare_queryable(key, lambda q: inbox_.push(convert, q))

    def _convert(self, query: zenoh.Query) -> PendingQuery[M]:
        payload = query.payload
        try:
            msg = decode_message(payload.to_bytes() if payload is not None else b"", self.expected)
        except MessageError as exc:
            self.rejects.add(exc.reason)
            _drop(query)
            return _SKIP
        return PendingQuery(query, self.key, msg)

    def close(self) -> None:
        _undeclare(self._queryable)

    def __enter__(self) -> QueryServer[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def request(
    session: zenoh.Session, key: str, msg: Message, expected: type[M], *, timeout_s: float
) -> M:
    """Send one query and return the first valid reply; BusError if none arrives in time.

    Blocking: call it from a service loop, never from a callback.
    """
    started = time.monotonic()
    replies = session.get(key, payload=encode_message(msg), timeout=timeout_s,
                          congestion_control=zenoh.CongestionControl.BLOCK)
    problems: list[str] = []
    timed_out = False
    for reply in replies:
        if reply.ok is None:
            text = reply.err.payload.to_bytes() if reply.err else b"?"
            if text == b"Timeout":  # what Zenoh answers when the timeout ends a held query
                timed_out = True
            else:
                problems.append(f"error reply: {text!r}")
            continue
        data: bytes = reply.ok.payload.to_bytes()
        try:
            answer: M = decode_message(data, expected)
        except MessageError as exc:
            problems.append(f"rejected reply ({exc.reason}): {exc.detail}")
            continue
        return answer
    if problems:
        raise BusError(f"query {key!r} expected a {expected.__name__}: {'; '.join(problems)}")
    if timed_out:
        raise BusError(f"query {key!r}: no {expected.__name__} within {timeout_s} s (a service "
                       "took the query and did not answer in time)")
    # Zenoh ends a query at once when nothing serves its key, or when the queryable dropped it
    # unanswered.
    raise BusError(f"query {key!r} ended after {(time.monotonic() - started) * 1e3:.0f} ms "
                   f"without a {expected.__name__}: no service took it, or it refused it (is "
                   "the service running and connected? its log says why it refused)")


def declare_alive(
    session: zenoh.Session, run: str, service: str, service_id: str
) -> zenoh.LivelinessToken:
    """This service's liveliness token (alive while the session is; use it in a with-block)."""
    return session.liveliness().declare_token(topics.alive(run, service, service_id))


class LivelinessWatch:
    """Tracks which liveliness tokens under a key expression are alive (event-driven)."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._alive: set[str] = set()
        self._changed = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(key_expr, self._on_sample,
                                                            history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(str(sample.key_expr))
            else:
                self._alive.discard(str(sample.key_expr))
            self._changed.notify_all()

    def alive(self) -> frozenset[str]:
        with self._changed:
            return frozenset(self._alive)

    def wait_for(self, keys: Iterable[str], timeout_s: float) -> frozenset[str]:
        """Wait until every key is alive; return the keys still missing (empty: all alive)."""
        wanted = frozenset(keys)
        with self._changed:
            self._changed.wait_for(lambda: wanted <= self._alive, timeout=timeout_s)
            return wanted - self._alive

    def close(self) -> None:
        _undeclare(self._sub)

    def __enter__(self) -> LivelinessWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_alive(session: zenoh.Session, run: str, keys: Iterable[str], timeout_s: float) -> None:
    """Block until every liveliness token in `keys` is alive; BusError naming the missing ones."""
    with LivelinessWatch(session, topics.alive_all(run)) as watch:
        missing = watch.wait_for(keys, timeout_s)
    if missing:
        raise BusError(f"not alive after {timeout_s} s: {sorted(missing)}")
