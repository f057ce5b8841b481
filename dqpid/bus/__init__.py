"""Thin helpers over Zenoh 1.x: config, sessions, publishers, subscriptions, queries, liveliness.

Modules: `session` (config, credentials, TLS, opening a session), `access` (a router's
access-control rules), `roles` (a run's per-role rules), `run_credentials` (a run's
credentials.json), `seal` (proof a message is the run's own), `inbox` (what a service loop
waits on), `pubsub` (publishers, subscriptions, queryables, queries), `liveliness`. Import
from `dqpid.bus`.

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

from dqpid.bus.access import (
    access_control_rules,
)
from dqpid.bus.inbox import (
    ACTIVE_S,
    BELL_JOIN_S,
    CHANNEL_CAPACITY,
    NAP_ACTIVE_S,
    NAP_IDLE_S,
    NAP_MIN_S,
    STREAM_BURST,
    WAKE,
    Blocking,
    Convert,
    Delivery,
    Inbox,
    Poll,
)
from dqpid.bus.liveliness import (
    LivelinessWatch,
    declare_alive,
    wait_alive,
)
from dqpid.bus.pubsub import (
    ENCODING,
    PendingQuery,
    Publisher,
    QueryServer,
    RejectCounter,
    Subscription,
    publisher_matched,
    request,
)
from dqpid.bus.seal import RUN_TOKEN_ENV, Seal, env_seal
from dqpid.bus.session import (
    CREDENTIALS_FILE_ENV,
    PASSWORD_ENV,
    TLS_CA_ENV,
    TLS_CERT_ENV,
    TLS_KEY_ENV,
    TLS_MUTUAL_ENV,
    USER_ENV,
    TlsFiles,
    env_credentials,
    env_credentials_file,
    env_tls,
    free_tcp_port,
    loopback,
    open_session,
    zenoh_config,
    zenoh_message,
)

__all__ = [
    "ACTIVE_S",
    "BELL_JOIN_S",
    "CHANNEL_CAPACITY",
    "CREDENTIALS_FILE_ENV",
    "ENCODING",
    "NAP_ACTIVE_S",
    "NAP_IDLE_S",
    "NAP_MIN_S",
    "PASSWORD_ENV",
    "RUN_TOKEN_ENV",
    "STREAM_BURST",
    "TLS_CA_ENV",
    "TLS_CERT_ENV",
    "TLS_KEY_ENV",
    "TLS_MUTUAL_ENV",
    "USER_ENV",
    "WAKE",
    "Blocking",
    "Convert",
    "Delivery",
    "Inbox",
    "LivelinessWatch",
    "PendingQuery",
    "Poll",
    "Publisher",
    "QueryServer",
    "RejectCounter",
    "Seal",
    "Subscription",
    "TlsFiles",
    "access_control_rules",
    "declare_alive",
    "env_credentials",
    "env_credentials_file",
    "env_seal",
    "env_tls",
    "free_tcp_port",
    "loopback",
    "open_session",
    "publisher_matched",
    "request",
    "wait_alive",
    "zenoh_config",
    "zenoh_message",
]
