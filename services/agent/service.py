"""The agent service: one Double Q-PID learner on the bus (protocol §3).

The learning step is `dqpid.learning.LearningStep`, the one `dqpid sim` runs; this service is
its bus adapter. The learner is built as `dqpid.inprocess.make_agent` builds it (no local
replay); its `Replay` port is `BusReplay` (replay_link.py) and its `Outbox` is this service.
Per StepResult(step=k) from its plant it learns (k > 0), then (k < steps) acts, publishing
GainCommand(step=k) and AgentStatus(step=k). With the replay service answering in scope "own",
a lockstep run is bit-identical to `dqpid sim`. At k == steps it publishes the final
AgentStatus, checkpoints and publishes Lifecycle "stopping"/"done".

Invariants:
- The robot never waits for replay: an unreachable or failing replay service means
  learning without a minibatch, counted as "replay_skipped" (replay_link.py).
- Every StepResult is checked (plant id, step number, shapes) before it reaches the learner;
  anything else is counted in ctx.rejects and ignored. The one exception: a plant whose first
  StepResults are all of one wrong layout (step_check.LayoutWatch) ends the agent with a
  MismatchError (exit 3, which the supervisor does not restart) naming the lengths.
- A plant silent for longer than `--stale-s` after the start (a lost link) is reported once
  (Lifecycle "running", counted as "links_lost") and again when it is heard from. In realtime a
  StepResult `--gap-steps` or more past the awaited one drops the pending decision instead of
  learning from it ("gap_dropped"): during the gap the plant held other gains.
- Checkpoints (`<dir>/<agent id>-<step>.npz`, atomic, newest three kept) are taken after the
  learning update of every `services.checkpoint_every`-th step, before the next decision, at the end
  and on stop. The file's step is `agent.step`, the plant step the learner has seen. One that
  cannot be written (a full disk) is one warning line and counted ("checkpoints_failed"):
  the learner goes on, only a restart would lose more.

The loop itself (checks, learning, re-synchronisation, checkpoints) is `loop.AgentService`.
"""


from __future__ import annotations

import argparse
import logging
import re
from collections.abc import Sequence
from pathlib import Path

from dqpid.argtypes import non_negative_float, non_negative_int, positive_float, positive_int
from dqpid.errors import ConfigError
from dqpid.services.agent.loop import AgentService
from dqpid.services.agent.resume import initial_agent
from dqpid.services.context import ServiceContext
from dqpid.services.runtime import common_parser, pre_parse_index, run_service

log = logging.getLogger("dqpid.agent")


def build_parser(index: int = 0) -> argparse.ArgumentParser:
    p = common_parser("agent", "A Double Q-PID learner that tunes one plant's PID gains.",
                      needs_scenario=True)
    p.set_defaults(id=f"agent{index}")
    p.add_argument("--index", type=non_negative_int, default=index,
                   help="agent index I: seeds stream(seed, 'agent', I); default id agent<I>")
    p.add_argument("--plant-id", default=None, help="the plant this agent controls (plant<I>)")
    p.add_argument("--replay-timeout-s", type=positive_float, default=2.0,
                   help="wait this long for a replay minibatch before learning without one")
    p.add_argument("--checkpoint-dir", type=Path, default=None,
                   help="write checkpoints here (every services.checkpoint_every steps of "
                        "the scenario, and at exit)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the newest checkpoint in --checkpoint-dir")
    p.add_argument("--replay-wait-s", type=non_negative_float, default=5.0,
                   help="at start, wait this long for the replay service to answer a probe")
    p.add_argument("--resend-s", type=positive_float, default=2.0,
                   help="re-send the last GainCommand after this long without a StepResult")
    p.add_argument("--stale-s", type=positive_float, default=None,
                   help="report the plant lost (Lifecycle) after this long without a "
                        "StepResult (default: 3 learning steps in realtime, 2 x --resend-s)")
    p.add_argument("--gap-steps", type=positive_int, default=3,
                   help="realtime: a StepResult this many steps past the awaited one ends a "
                        "gap; the decision taken before it is dropped, not learned from")
    p.add_argument("--announce-s", type=non_negative_float, default=0.0,
                   help="repeat Lifecycle 'ready' this often until the run starts (0: once); "
                        "for agents started on another machine before the supervisor")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_service("agent", build_parser(pre_parse_index(argv)), body, argv)


def body(ctx: ServiceContext) -> int:
    if ctx.scenario is None:
        raise ConfigError("the agent service needs --scenario FILE")
    args, services = ctx.args, ctx.scenario.services
    # From the scenario only (no flag shadows them); the loop reads them beside its flags.
    args.replay_scope, args.checkpoint_every = services.replay_scope, services.checkpoint_every
    check_args(args)
    agent, resumed_from = initial_agent(ctx.scenario, ctx.id, ctx.args.index,
                                        ctx.args.resume, ctx.args.checkpoint_dir)
    service = AgentService(ctx, ctx.scenario, agent, resumed_from)
    with service:
        service.wait_for_replay()
        ctx.lifecycle("ready", service.start_detail)
        try:
            code = service.serve()
        finally:
            service.at_exit()
    return code


def check_args(args: argparse.Namespace) -> None:
    """What the parser cannot check flag by flag (each flag's own range it checks)."""
    if args.resume and args.checkpoint_dir is None:
        raise ConfigError("--resume needs --checkpoint-dir DIR")
    # The index, not the id, picks the plant and the seed stream: `--id agent1` alone would be
    # agent1's role driving plant0 with agent0's seeds.
    named = re.fullmatch(r"agent(\d+)", args.id)
    if named and int(named.group(1)) != args.index:
        raise ConfigError(f"--id {args.id} with --index {args.index}: agent<I> drives "
                          f"plant<I> with seed stream I; give --index {int(named.group(1))} "
                          f"(the id follows it)")
