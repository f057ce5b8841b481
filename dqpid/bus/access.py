"""Zenoh access-control rules for a run's router: who may publish, subscribe and query what."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from dqpid import topics
from dqpid.errors import BusError
from dqpid.service_kinds import AGENT, KINDS, SUPERVISOR_PUBLISHES

# Zenoh 1.x ACL message names. What any listed session may do anywhere in the run (both ways):
# subscribe, for data and liveliness, and query liveliness. Data queries are not among them: a
# replay query stores transitions, so an agent may send one only on its own key.
_OBSERVE = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
# What the router may hand any listed session (egress): samples, queries (to the queryable),
# replies, the declarations.
_DELIVER = ("put", "query", "reply", "declare_queryable", "liveliness_token")
# What only the role that answers a query may send the router (ingress).
_ANSWER = ("declare_queryable", "reply")


def access_control_rules(
    agents: Mapping[str, str | None], services: Iterable[str] = (), *,
    supervisors: Iterable[str] = (), run: str | None = None,
) -> dict[str, Any]:
    """A Zenoh `access_control` block for a router: each user publishes only what its role
    publishes in the topic table (`dqpid.topics`).

    `agents` maps a user name to the agent id it may act as (None: any agent's): it may publish
    that agent's gain commands and status, its own lifecycle and heartbeat (never plant data,
    the run's control or metadata), query the replay on that agent's key (which stores
    transitions in its name), and declare that agent's liveliness token. `services` are the
    other services' user names (plant, replay, logger, router): what those kinds publish in
    `dqpid.service_kinds` (plant data, replay stats) and their own lifecycles, the queryables
    they answer (replay/sample) and their replies, and their liveliness tokens. `supervisors`,
    if given, are the only users that may publish the run's control (start/stop) and metadata
    and declare the supervisor's token, which the services then may not; without them the
    services' users may (a supervisor that shares their user). Everyone listed may subscribe
    (and query liveliness) anywhere under `dqpid/`. Anything else, and every session whose user
    is not listed, is denied (default_permission "deny"). `run` limits the rules to one run id
    (default: every run). Only traffic that crosses the router is filtered: sessions must reach
    each other through it (client mode, or peers whose own endpoints the others cannot reach).
    """
    services, supervisors = tuple(services), tuple(supervisors)
    users = [*agents, *services, *supervisors]
    if not agents or len(set(users)) != len(users) or not all(_user_ok(u) for u in users):
        raise BusError(f"access_control_rules: need at least one agent user and distinct, "
                       f"non-empty user names without ':', got agents {sorted(agents)}, "
                       f"services {sorted(services)}, supervisors {sorted(supervisors)}")
    fixed = {} if run is None else {"run": run}
    everything = topics.everything(topics.check_id(run, "run id") if run else None)
    # The services' users act as every kind but the agent (whose user is bound to one id).
    others = [kind for kind in KINDS if kind is not AGENT]
    run_wide = list(SUPERVISOR_PUBLISHES)  # control, meta
    per_service = (topics.LIFECYCLE, topics.HEARTBEAT)  # keyed by service kind and id
    published = {s.key for kind in others for s in kind.publishes}
    published |= set() if supervisors else {s.key for s in run_wide}
    by_services = [s for s in topics.TOPICS if s.key in published]  # in the table's order
    answered = [s for kind in others for s in kind.answers]
    own_kinds = [kind.name for kind in others]
    token_kinds = own_kinds if supervisors else [*own_kinds, topics.SUPERVISOR_KIND]
    rules: list[dict[str, Any]] = [
        _rule("dqpid-observe", _OBSERVE, ["ingress", "egress"], [everything]),
        _rule("dqpid-deliver", _DELIVER, ["egress"], [everything]),
        _rule("dqpid-publish", ["put"], ["ingress"], [
            *(topics.wildcard(spec, **fixed) for spec in by_services),
            *(topics.wildcard(spec, **fixed, service=kind)
              for spec in per_service for kind in own_kinds)]),
        _rule("dqpid-answer", _ANSWER, ["ingress"],
              [topics.wildcard(spec, **fixed) for spec in answered]),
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
            *(topics.wildcard(spec, **own) for spec in AGENT.publishes),
            topics.wildcard(topics.LIFECYCLE, **me),
            topics.wildcard(topics.HEARTBEAT, **me),
        ]))
        rules.append(_rule(f"dqpid-agent-{i}-replay", ["query"], ["ingress"],
                           [topics.wildcard(topics.REPLAY_SAMPLE, **own)]))
        rules.append(_rule(f"dqpid-agent-{i}-alive", ["liveliness_token"], ["ingress"],
                           [topics.wildcard(topics.ALIVE, **me)]))
        subjects.append({"id": f"dqpid-agent-{i}", "usernames": [user]})
        policies.append({"id": f"dqpid-agent-{i}", "subjects": [f"dqpid-agent-{i}"],
                         "rules": [*base, f"dqpid-agent-{i}", f"dqpid-agent-{i}-replay",
                                   f"dqpid-agent-{i}-alive"]})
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


