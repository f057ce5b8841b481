"""Per-role access rules for a run whose sessions all pass one router (the run's hub).

Each user is one process of the run, named by its service kind and id ("plant", "plant0"):
it may publish only its own rows of the topic table (`dqpid.service_kinds`: plant i its
StepResults and PlantStates, agent i its GainCommands and status, the replay its stats), its
own lifecycle and heartbeat keys and liveliness token, query only what its kind queries in its
own name (agent i: replay/sample/agent<i>), and answer only the queries its kind answers.
Observers may subscribe and publish nothing. Everyone listed may subscribe to every key of the
run; anything else is denied (default "deny"), and so is every user not listed. The
supervisor, if it is the router itself, needs no rule: its own session's samples enter no
filtered link. A supervisor that is a client of another router is the user with kind
"supervisor": it alone may publish the run's control and metadata.

Zenoh checks a user name only on links that user opened to the checking session (the side
that accepts a link learns who connected, the other side does not), so the rules hold where
every session is a client of the router that carries them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from dqpid import topics
from dqpid.bus.run_credentials import RunCredentials
from dqpid.errors import BusError
from dqpid.service_kinds import BY_NAME, SUPERVISOR_PUBLISHES

_OBSERVE = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
_DELIVER = ("put", "query", "reply", "declare_queryable", "liveliness_token")


def _own_keys(kind: str, sid: str, run: str) -> dict[str, list[str]]:
    """Message name -> the key expressions a process of `kind` with id `sid` may send."""
    if kind == topics.SUPERVISOR_KIND:
        puts = [topics.wildcard(spec, run=run) for spec in SUPERVISOR_PUBLISHES]
        return {"put": puts, "liveliness_token": [topics.alive(run, kind, sid)]}
    row = BY_NAME[kind]
    own = {"plant": {"plant": sid}, "agent": {"agent": sid}}.get(kind, {})

    def mine(spec: topics.TopicSpec) -> str:
        parts = {k: v for k, v in own.items() if f"<{k}>" in spec.key}
        return topics.wildcard(spec, run=run, **parts)

    puts = [mine(spec) for spec in row.publishes]
    puts += [topics.lifecycle(run, kind, sid), topics.heartbeat(run, kind, sid)]
    queries = [mine(spec) for spec in row.subscribes if spec.kind == "query"]
    answers = [mine(spec) for spec in row.answers]
    keys = {"put": puts, "query": queries, "declare_queryable": answers, "reply": answers,
            "liveliness_token": [topics.alive(run, kind, sid)]}
    return {message: exprs for message, exprs in keys.items() if exprs}


def role_rules(roles: Mapping[str, tuple[str, str]], run: str,
               observers: Iterable[str] = ()) -> dict[str, Any]:
    """A Zenoh `access_control` block: `roles` maps a user to the (kind, id) it acts as."""
    observers = tuple(observers)
    users = [*roles, *observers]
    if len(set(users)) != len(users) or not all(u and ":" not in u for u in users):
        raise BusError(f"role_rules: need distinct user names without ':', got {sorted(users)}")
    for kind, _ in roles.values():
        if kind != topics.SUPERVISOR_KIND and kind not in BY_NAME:
            raise BusError(f"role_rules: no service kind {kind!r}")
    everything = topics.everything(topics.check_id(run, "run id"))
    rules: list[dict[str, Any]] = [
        _rule("observe", _OBSERVE, ["ingress", "egress"], [everything]),
        _rule("deliver", _DELIVER, ["egress"], [everything]),
    ]
    subjects = [{"id": "everyone", "usernames": users}]
    policies = [{"id": "everyone", "subjects": ["everyone"], "rules": ["observe", "deliver"]}]
    for i, (user, (kind, sid)) in enumerate(roles.items()):
        own = []
        for message, exprs in _own_keys(kind, topics.check_id(sid, "service id"), run).items():
            own.append(f"role-{i}-{message}")
            rules.append(_rule(own[-1], [message], ["ingress"], exprs))
        subjects.append({"id": f"role-{i}", "usernames": [user]})
        policies.append({"id": f"role-{i}", "subjects": [f"role-{i}"], "rules": own})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _rule(rid: str, messages: Iterable[str], flows: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "messages": list(messages), "flows": flows,
            "key_exprs": keys}


def credential_rules(creds: RunCredentials, run: str) -> dict[str, Any]:
    """The hub's rules for a credentials file: each role's user acts as its own (kind, id)
    only; roles without a kind (the observer) may only watch."""
    roles = {r.user: (r.kind, "supervisor0" if r.kind == topics.SUPERVISOR_KIND else sid)
             for sid, r in creds.roles.items() if r.kind}
    return role_rules(roles, run, observers=[r.user for r in creds.roles.values()
                                             if not r.kind])
