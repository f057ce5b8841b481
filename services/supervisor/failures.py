"""How a run fails: the exceptions `dqpid run` turns into one line and an exit code.

Both are DQPIDErrors; str() is ONE line naming the service and what happened (the last lines
of its log, where there is one, are in `.detail`), so the console, the summary and pids.json
can repeat it as it is.
"""

from __future__ import annotations

from dqpid.errors import DQPIDError


class RunFailed(DQPIDError):
    """The run could not complete; str() is one line naming the service and why."""

    def __init__(self, message: str, detail: str = "") -> None:
        super().__init__(message)
        self.detail = detail  # e.g. the last lines of the failed service's log


class RunInterrupted(RunFailed):
    """The supervisor was asked to stop (SIGTERM, SIGINT) before the run completed.

    `at_step`: stopped while the run ran; its message is rewritten with the step the agents
    stopped at once they have (Supervisor.finish_failure).
    """

    def __init__(self, message: str, signum: int, at_step: bool = False) -> None:
        super().__init__(message)
        self.signum = signum
        self.at_step = at_step



def first_line(text: str) -> str:
    return text.strip().splitlines()[0] if text.strip() else ""


def logged_error(tail: str) -> str:
    """The message of the last ERROR line of a service's log tail ("" if none)."""
    for line in reversed(tail.splitlines()):
        _, sep, message = line.partition("] ERROR ")
        if sep:
            return message.strip()
    return ""
