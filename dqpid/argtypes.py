"""argparse types shared by the CLI and the services: a bad flag is a usage error naming it."""

from __future__ import annotations

import argparse
import re

from dqpid.schemas.live import live_address
from dqpid.schemas.scenario_checks import ENDPOINT_PATTERN, MAX_STEPS


def positive_int(text: str) -> int:
    """An integer > 0 (the message names what was given)."""
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be an integer > 0, got {text}")
    return value


def step_count(text: str) -> int:
    """--steps: learning steps, 1..MAX_STEPS (as the scenario's `steps`; said as the flag's)."""
    value = positive_int(text)
    if value > MAX_STEPS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_STEPS} (MAX_STEPS), got {text}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0 (seeds: numpy's SeedSequence refuses negative ones)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = float(text)
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = float(text)
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def endpoint(text: str) -> str:
    """A Zenoh endpoint, <protocol>/<address> (checked here, so Zenoh never sees a bad one)."""
    if not re.fullmatch(ENDPOINT_PATTERN, text):
        raise argparse.ArgumentTypeError(
            f"expected an endpoint like tcp/127.0.0.1:7447, got {text!r}")
    return text


def live_view_address(text: str) -> str:
    """`[HOST:]PORT` for the live view (kept as given: the scenario holds it so)."""
    try:
        live_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text
