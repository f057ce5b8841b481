"""The scenario keys of learners on other machines: [services] remote_agents, router, run_id."""

from __future__ import annotations

import pytest

from dqpid.errors import ConfigError
from dqpid.schemas.scenario import scenario_from_dict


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
