"""Fixtures of the plant service tests."""

from __future__ import annotations

import pytest

from tests.plants.plant_helpers import MakeScenario, build_scenario


@pytest.fixture
def make_scenario() -> MakeScenario:
    return build_scenario
