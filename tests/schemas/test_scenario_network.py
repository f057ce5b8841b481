"""The scenario keys of learners on other machines ([services] remote_agents, router, run_id)
and of the live view (live, pace)."""

from __future__ import annotations

import pytest

from dqpid.errors import ConfigError
from dqpid.schemas.scenario import check_launchable, scenario_from_dict


def test_defaults_keep_everything_local() -> None:
    cfg = scenario_from_dict({"name": "x"}).services
    assert (cfg.remote_agents, cfg.router, cfg.run_id) == (False, "", "")


def test_remote_agents_with_a_router_and_a_fixed_run_id() -> None:
    cfg = scenario_from_dict({"name": "x", "services": {
        "remote_agents": True, "router": "tcp/198.18.1.1:7447", "run_id": "lab-1"}}).services
    assert cfg.remote_agents and cfg.router == "tcp/198.18.1.1:7447" and cfg.run_id == "lab-1"


@pytest.mark.parametrize(("services", "key"), [
    ({"remote_agents": True}, "$.services.remote_agents"),
    ({"run_id": "a/b"}, "$.services.run_id"),
    ({"run_id": "*"}, "$.services.run_id"),
    ({"router": "198.18.1.1:7447"}, "$.services.router"),
])
def test_bad_network_keys_name_the_key(services: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace("$", r"\$").replace(".", r"\.")):
        scenario_from_dict({"name": "x", "services": services})


@pytest.mark.parametrize(("scenario", "key"), [
    ({"services": {"live": "localhost"}}, "$.services.live"),
    ({"services": {"live": "host:99999"}}, "$.services.live"),
    ({"services": {"pace": -1.0}}, "$.services.pace"),
    ({"mode": "realtime", "services": {"pace": 10.0}}, "$.services.pace"),
])
def test_bad_live_view_keys_name_the_key(scenario: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace("$", r"\$").replace(".", r"\.")):
        scenario_from_dict({"name": "x", **scenario})


def test_a_pace_too_slow_for_the_step_timeout_is_refused_at_launch() -> None:
    slow = scenario_from_dict({"name": "x", "services": {"pace": 0.01}})  # 100 s a step
    with pytest.raises(ConfigError, match=r"\$\.services\.pace: a learning step would take 100"):
        check_launchable(slow)
    check_launchable(scenario_from_dict({"name": "x", "services": {"pace": 0.5, "live": "1"}}))
