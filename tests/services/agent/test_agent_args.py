"""The agent's flags that only make sense together: an id of the form agent<N> names index N,
which picks the plant it drives and its seed stream."""

from __future__ import annotations

import pytest

from dqpid.errors import ConfigError
from dqpid.services.agent.service import build_parser, check_args
from dqpid.services.runtime import pre_parse_index


def parse(*argv: str) -> object:
    args = build_parser(pre_parse_index(list(argv))).parse_args(
        ["--scenario", "scenarios/husky.toml", *argv])
    check_args(args)
    return args


def test_an_agent_id_that_names_another_index_is_refused_saying_which() -> None:
    with pytest.raises(ConfigError, match=r"--id agent1 with --index 0: agent<I> drives "
                                          r"plant<I> with seed stream I; give --index 1"):
        parse("--id", "agent1")


@pytest.mark.parametrize("argv", [(), ("--index", "1"), ("--index", "1", "--id", "agent1"),
                                  ("--id", "learner-a"), ("--id", "learner-a", "--index", "2")])
def test_matching_or_free_ids_are_taken(argv: tuple[str, ...]) -> None:
    parse(*argv)
