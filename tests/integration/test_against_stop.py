"""A stop signal while `dqpid run --against` runs its baseline: the baseline is abandoned.

Proves: SIGINT or SIGTERM sent once the command says its baseline runs ends it with 128 + the
signal (130, 143), its last stderr line says the baseline was abandoned and where the run's
results are, and summary.json is the completed run's (metrics, services, recording) with
`against_abandoned` instead of a comparison.

The baseline is held where it cannot finish before the signal, with no timing guess:
`fixed-tuned` reads its grid-searched gains from the tuning cache (DQPID_CACHE_DIR), and the
cache entry here is a FIFO, so the baseline blocks opening it. A process-wide signal may be
taken by another thread of the process (Zenoh's, say), and Python runs its handler in the main
thread only once that is back from the blocking open; so after the signal the test feeds the
FIFO (once the baseline has it open) bytes that are no cache entry: the open returns, and the
baseline, had the signal not stopped it, would go on to seconds of grid search. (Before, the
supervisor's handler, still installed, took the signal and the baseline went on: ignored.)
"""

from __future__ import annotations

import errno
import os
import signal
import time
from pathlib import Path

import pytest

from dqpid.cli_common import scenario_with_args
from dqpid.plants.tuning import tuning_cache_key
from tests.integration.run_harness import SCENARIOS, DqpidRun, start_run

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

STEPS = 20
STARTED = "against fixed-tuned: running the same scenario and seed in process"


def wait_stderr_line(run: DqpidRun, prefix: str, timeout_s: float = 90.0) -> None:
    """Until a line of the run's stderr starts with `prefix` (it is written, flushed, at once)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(line.startswith(prefix) for line in run.stderr().splitlines()):
            return
        if run.popen.poll() is not None:
            pytest.fail(f"dqpid run exited with {run.popen.returncode} before {prefix!r}:\n"
                        f"{run.stderr()}")
        time.sleep(0.02)
    pytest.fail(f"no line {prefix!r} after {timeout_s} s:\n{run.stderr()}")


def unblock(fifo: Path, run: DqpidRun) -> None:
    """Once the baseline waits in its open of `fifo`, give it bytes that are no cache entry;
    nothing if the run exits first (the signal reached its main thread in the open)."""
    while run.popen.poll() is None:
        try:
            fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)  # ENXIO: no reader has it open
        except OSError as exc:
            if exc.errno != errno.ENXIO:
                raise
            time.sleep(0.01)
            continue
        os.write(fd, b"not a cache entry")
        os.close(fd)
        return


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_signal_abandons_the_baseline_and_keeps_the_runs_results(
    tmp_path: Path, signum: signal.Signals, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = SCENARIOS / "husky-demo.toml"
    cache = tmp_path / "cache"
    key = tuning_cache_key(scenario_with_args(str(path), None, STEPS, None), "grid")
    (cache / "tuning").mkdir(parents=True)
    entry = cache / "tuning" / f"grid-{key}.json"
    os.mkfifo(entry)  # opening it to read blocks until a writer comes
    monkeypatch.setenv("DQPID_CACHE_DIR", str(cache))
    run = start_run(path, tmp_path / "run", "--steps", str(STEPS), "--against", "fixed-tuned",
                    "--quiet")
    try:
        wait_stderr_line(run, STARTED)
        run.popen.send_signal(signum)
        unblock(entry, run)
        assert run.wait(30) == 128 + signum, run.stderr()
    finally:
        run.kill_everything()
    err = run.stderr()
    assert err.strip().splitlines()[-1] == (
        f"dqpid run: --against fixed-tuned abandoned by {signum.name} after 0 of {STEPS} steps; "
        f"the run completed and its results are kept in {run.out / 'summary.json'}, without the "
        f"comparison (exit code {128 + signum})")
    assert "Traceback" not in err
    summary = run.summary()
    assert summary["failed"] is None and summary["steps_done"] == STEPS
    assert summary["recording"]["complete"] and summary["recording"]["missing_ticks"] == []
    assert set(summary["metrics"]["iae"]) == {"v_x", "w_z"}
    assert all(s["exit_code"] == 0 for s in summary["services"].values())
    assert "against" not in summary
    assert summary["against_abandoned"] == {"baseline": "fixed-tuned", "signal": signum.name,
                                            "steps_done": 0, "steps": STEPS,
                                            "prefix_steps_done": 0}
    out = run.stdout()
    assert "IAE (filtered)" in out and "against fixed-tuned (" not in out  # no comparison block
    assert entry.exists() and not list(cache.rglob("*.tmp*"))  # the cache was left as it was
