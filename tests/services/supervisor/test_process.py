"""Child processes: killing a hung one, and one that outlives SIGKILL, keep exit codes per pid."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from dqpid.services.supervisor import process
from dqpid.services.supervisor.plan import ServiceSpec
from dqpid.services.supervisor.process import Child

pytestmark = pytest.mark.timeout(60)


def _child(tmp_path: Path, code: str) -> Child:
    argv = (sys.executable, "-c", code)
    spec = ServiceSpec("replay", "replay0", argv, "", restart_argv=argv)
    return Child(spec, tmp_path / "logs")


def test_kill_hung_ends_a_process_that_ignores_sigterm_and_keeps_it_restartable(
    tmp_path: Path,
) -> None:
    c = _child(tmp_path, "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                         "print('ready', flush=True); time.sleep(60)")

    def started(n: int) -> None:
        assert c.proc is not None
        while c.log_path.read_text().count("ready") < n:  # SIGTERM is ignored from here on
            assert c.proc.poll() is None

    c.start()
    started(1)
    assert c.kill_hung(0.2) == -signal.SIGKILL
    assert c.exit_codes == [-signal.SIGKILL] and not c.stopping
    c.start(restart=True)  # the log is still open: the restart appends to it
    started(2)
    assert c.kill_hung(0.2) == -signal.SIGKILL
    assert (c.restarts, len(c.pids), c.exit_codes) == (1, 2, [-signal.SIGKILL] * 2)
    c.close_log()


class _Unkillable:
    """A process that outlives SIGKILL (as one in uninterruptible sleep may, for a while)."""

    pid = 4242
    returncode = None

    def poll(self) -> None:
        return None

    def send_signal(self, signum: int) -> None:
        pass

    def kill(self) -> None:
        pass

    def wait(self, timeout: float | None = None) -> int:
        raise subprocess.TimeoutExpired("unkillable", timeout or 0.0)


@pytest.mark.parametrize("how", ["kill_hung", "terminate"])
def test_a_process_that_outlives_sigkill_is_recorded_as_killed(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, how: str
) -> None:
    monkeypatch.setattr(process, "KILL_WAIT_S", 0.01)
    c = _child(tmp_path, "")
    c.proc = _Unkillable()  # type: ignore[assignment]
    c.pids.append(_Unkillable.pid)
    c._reaped = False  # as start() leaves it
    code = c.kill_hung(0.01) if how == "kill_hung" else c.terminate(0.01)
    assert code == -signal.SIGKILL
    assert c.exit_codes == [-signal.SIGKILL] and c.reap() == -signal.SIGKILL  # recorded once
    assert c.last_exit == -signal.SIGKILL
