"""A run whose learners are started elsewhere says how to start them, and one that never comes
fails in one line naming it and the command (not a bare "services not ready")."""

from __future__ import annotations

from pathlib import Path

import pytest

from dqpid.bus import free_tcp_port
from tests.integration.conftest import Launch
from tests.integration.run_harness import scenario_variant

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def test_a_learner_that_never_joins_fails_the_run_naming_how_to_start_it(
    launch: Launch, tmp_path: Path
) -> None:
    # A fleet: each learner's command names its index, which picks the plant it drives.
    scenario = scenario_variant("husky-fleet", tmp_path / "fleet.toml", steps=3,
                                remote_agents=True, run_id="lonely-1", startup_timeout_s=2.0,
                                router=f"tcp/127.0.0.1:{free_tcp_port()}")
    run = launch(scenario, name="lonely")
    assert run.wait(60) == 1
    waiting = [ln for ln in run.stdout().splitlines() if ln.startswith("waiting up to")]
    assert len(waiting) == 2, run.stdout()
    for i, line in enumerate(waiting):
        assert f"agent{i} to join from its machine" in line, run.stdout()
        assert f"copy {run.out / f'credentials-agent{i}.json'}" in line
        assert f"dqpid service agent --run lonely-1 --index {i} --scenario" in line
        assert line.endswith(f"--credentials credentials-agent{i}.json --checkpoint-dir ckpt")
    lines = [ln for ln in run.stderr().splitlines() if "no learner joined" in ln]
    assert lines, run.stderr()
    assert ("within 2 s (services.startup_timeout_s): agent0, agent1 never reported ready"
            in lines[0])
    assert "--index I --credentials credentials-agentI.json" in lines[0]
