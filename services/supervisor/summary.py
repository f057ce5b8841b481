"""The summary of a distributed run: `dqpid sim`'s summary from the recording, plus the run's
own facts (services, restarts, rejects, per-plant metrics of a fleet).

Everything about the control and learning comes from DIR/run.mcap (and its part files) only,
so it is what `dqpid report` would see. The supervisor adds what only it knows:

- `services.<id>`: kind, exit_code (of the last process), exit_codes, restarts, hung (how
  often it was killed because its heartbeats stopped), pids, the
  service's final report (`rejected` by reason, `counters`), `starts` (one per process: the
  detail of its "ready" event, "fresh" where it gave none; for an agent that re-synchronised
  after a restart what that came to, e.g. "back at step 89 from its step-50 checkpoint: 39
  steps of learning lost") and, parsed from them, `recovered` (replay: transitions recovered
  at each start), `resumed_at` (agent: the checkpoint step each --resume continued from) and
  `learning_lost` (agent: steps of learning lost at each re-synchronisation).
- `rejected`: the services' rejects summed by reason (a process killed -9 never reports).
- `steps_done`: the step the run got to (the slowest agent's last status; `steps` is the
  scenario's, planned).
- `plants.<plant id>`: per plant/agent pair, ticks/steps/commands recorded vs expected, the
  whole-run tracking metrics of that pair and its learner's last status (skipped_foreign).
- `failed`: None, or the one-line reason the run failed.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

from dqpid.analysis.coverage import coverage_text
from dqpid.analysis.from_recording import pair_summary, summary_from_recording
from dqpid.analysis.recording import read_run
from dqpid.cli_common import fleet_lines
from dqpid.errors import DQPIDError
from dqpid.recording import RECORDING_FILE
from dqpid.schemas.messages import RESUMED_AT
from dqpid.schemas.scenario import Scenario
from dqpid.services.supervisor.failures import RunFailed, RunInterrupted
from dqpid.services.supervisor.process import signal_name
from dqpid.services.supervisor.run import Supervisor, install_stop

_RECOVERED = re.compile(r"recovered (\d+) transitions")
_RESUMED = re.compile(re.escape(RESUMED_AT) + r"(\d+)|from its step-(\d+) checkpoint")
_LOST = re.compile(r"(\d+) steps? of learning lost|(no) learning lost")


def _resumed_at(starts: list[str]) -> list[int]:
    return [int(m.group(1) or m.group(2)) for d in starts if (m := _RESUMED.search(d))]


def _learning_lost(starts: list[str]) -> list[int]:
    return [int(m.group(1) or 0) for d in starts if (m := _LOST.search(d))]


def _readable(starts: list[str]) -> list[str]:
    """A start without a detail (e.g. a plant's) is a fresh one."""
    return [d or "fresh" for d in starts]


def services_report(sup: Supervisor) -> dict[str, Any]:
    reports = sup.final_reports()
    out: dict[str, Any] = {}
    for c in sup.children:
        final = reports.get(c.spec.id, {})
        starts = _readable(sup.watch.ready_details.get(c.spec.key, []))
        entry: dict[str, Any] = {
            "kind": c.spec.name,
            "exit_code": c.last_exit,
            "exit_codes": list(c.exit_codes),
            "restarts": c.restarts,
            "hung": sup.hung.get(c.spec.key, 0),
            "pid": c.pid,
            "pids": list(c.pids),
            "rejected": dict(final.get("rejected", {})),
            "counters": dict(final.get("counters", {})),
            "starts": list(starts),
        }
        if c.spec.name == "replay":
            entry["recovered"] = [int(m.group(1)) for d in starts if (m := _RECOVERED.search(d))]
        if c.spec.name == "agent":
            entry["resumed_at"] = _resumed_at(starts)
            entry["learning_lost"] = _learning_lost(starts)
        out[c.spec.id] = entry
    for key in sorted(sup.external_plants):  # joined from elsewhere: what it reported
        sid = key.split("/", 1)[1]
        final = reports.get(sid, {})
        out[sid] = {
            "kind": "plant", "remote": True, "exit_code": final.get("exit_code"),
            "restarts": 0, "rejected": dict(final.get("rejected", {})),
            "counters": dict(final.get("counters", {})),
            "starts": _readable(list(dict.fromkeys(sup.watch.ready_details.get(key, [])))),
        }
    for key in sorted(sup.remote_agents):  # started elsewhere: what their lifecycles said
        sid = key.split("/", 1)[1]
        final = reports.get(sid, {})
        starts = _readable(list(dict.fromkeys(sup.watch.ready_details.get(key, []))))  # again
        out[sid] = {
            "kind": "agent", "remote": True, "exit_code": final.get("exit_code"),
            "restarts": sup.remote_rejoins.get(key, 0),  # came back after it had left
            "rejected": dict(final.get("rejected", {})),
            "counters": dict(final.get("counters", {})), "starts": starts,
            "resumed_at": _resumed_at(starts), "learning_lost": _learning_lost(starts),
        }
    return out


def merged_rejects(services: dict[str, Any]) -> dict[str, int]:
    rejected: dict[str, int] = {}
    for svc in services.values():
        for reason, n in svc.get("rejected", {}).items():
            rejected[reason] = rejected.get(reason, 0) + int(n)
    return dict(sorted(rejected.items()))


def recording_summary(
    mcap: Path, scenario: Scenario, wall_time_s: float, steps_done: int = 0
) -> dict[str, Any]:
    """`dqpid sim`'s summary of plant0/agent0 from the recording, plus `plants`; the ticks
    expected count at least the `steps_done` the supervisor heard the agents report."""
    rec = read_run(mcap)
    summary = summary_from_recording(rec, wall_time_s=wall_time_s, steps_done=steps_done)
    summary["plants"] = {f"plant{i}": pair_summary(rec, scenario, i, steps_done)
                         for i in range(scenario.services.plants)}
    return summary


def run_and_summarise(
    scenario: Scenario, out_dir: Path, progress: bool = True,
    supervisor: Supervisor | None = None, insecure: bool = False,
) -> tuple[int, dict[str, Any]]:
    """Execute a run and build its summary; (exit code, summary).

    `supervisor`: one built already (e.g. external.ExternalSupervisor); default a Supervisor.

    Exit codes: 0 completed, 1 failed (summary["failed"] says why), 128 + N stopped by signal N.
    A run that did not complete is said at once on stderr, before anything of its summary is
    printed (`outcome_line`: FAILED/STOPPED, how far it got, why; a failed service's log tail);
    the caller prints the final line.
    """
    sup = (supervisor if supervisor is not None
           else Supervisor(scenario, out_dir, progress, insecure=insecure))
    install_stop(sup)
    code, tail = 0, ""
    try:
        sup.execute()
    except RunInterrupted as exc:
        code = 128 + exc.signum
    except RunFailed as exc:
        code, tail = 1, exc.detail
    except DQPIDError as exc:  # e.g. the supervisor's own session could not be opened
        sup.error, code = str(exc), 1
    if code != 0:
        print(outcome_line(sup.error or "unknown failure", sup.steps_done(), scenario.steps, code),
              file=sys.stderr)
        if tail:
            print("  last lines of its log:\n" + "\n".join(f"    {line}"
                                                          for line in tail.splitlines()),
                  file=sys.stderr)
    summary: dict[str, Any] = {}
    mcap = out_dir / RECORDING_FILE
    if scenario.services.logger and mcap.exists():
        try:
            summary = recording_summary(mcap, scenario, sup.run_wall_s, sup.steps_done())
        except DQPIDError as exc:
            summary["summary_error"] = str(exc)
            if code == 0:
                code, sup.error = 1, f"cannot summarise {mcap}: {exc}"
    services = services_report(sup)
    summary.setdefault("steps", scenario.steps)  # planned; without a recording too
    # What the supervisor's own subscriptions refused (forged or misaddressed reports).
    own = {"supervisor": {"rejected": dict(sorted(sup.watch.rejects.snapshot().items()))}}
    summary.update(mode=scenario.mode, run_id=sup.run_id, startup_s=sup.startup_s,
                   steps_done=sup.steps_done(), services=services, failed=sup.error,
                   supervisor=own["supervisor"], rejected=merged_rejects({**services, **own}),
                   secured=sup.creds is not None)
    return code, summary


def outcome_line(why: str, done: int, steps: int, code: int) -> str:
    """What `dqpid run` says first about a run that did not complete (the summary after it
    covers only the steps done); the final line (`final_line`) says it again, in full."""
    if code > 128:
        return f"dqpid run: STOPPED by {signal_name(code - 128)} after {done} of {steps} steps"
    return f"dqpid run: FAILED after {done} of {steps} steps: {why}"


def exits_text(codes: list[int], last: int | None) -> str:
    """"exit 0", "exit -9 (SIGKILL)", or every process's: "exits -9 (SIGKILL), 0"."""
    def one(code: int | None) -> str:
        return f"{code} ({signal_name(-code)})" if code is not None and code < 0 else str(code)

    if len(codes) > 1:
        return "exits " + ", ".join(one(c) for c in codes)
    if last is None and not codes:  # never started here, or never reported its exit
        return "no exit code"
    return f"exit {one(last)}"


def rejects_text(services: dict[str, Any]) -> str:
    """"rejected 1 (plant0 duplicate_step 1)": the total, then by service and reason."""
    parts = [f"{sid} {reason} {n}" for sid, svc in services.items()
             for reason, n in sorted(svc.get("rejected", {}).items()) if n]
    total = sum(int(n) for svc in services.values() for n in svc.get("rejected", {}).values())
    return f"rejected {total}" + (f" ({', '.join(parts)})" if parts else "")


def own_rejects(summary: dict[str, Any]) -> dict[str, Any]:
    """The supervisor's own rejects as one more entry for `rejects_text` (none: nothing)."""
    own = summary.get("supervisor", {})
    return {"supervisor": own} if own.get("rejected") else {}


def report_lines(summary: dict[str, Any], out: Path) -> list[str]:
    """What `dqpid run` prints after the metrics: services, fleet members, recording, files."""
    lines = ["  services: " + "; ".join(
        f"{k}{' (remote)' if v.get('remote') else ''} "
        f"{exits_text(v.get('exit_codes', []), v['exit_code'])} "
        f"restarts {v['restarts']}" + (f" (hung {v['hung']})" if v.get("hung") else "")
        for k, v in summary["services"].items())]
    lines += viewer_lines(summary)
    lines += fleet_lines(summary)
    if "recording" in summary:
        rec = summary["recording"]
        parts = f" in {len(rec['parts'])} parts" if len(rec["parts"]) > 1 else ""
        lines.append(f"  recorded {sum(rec['messages_per_topic'].values())} messages{parts}, "
                     f"dropped {sum(rec['dropped'].values())}, "
                     f"{rejects_text({**summary['services'], **own_rejects(summary)})}")
        lines += coverage_lines(summary)
    files = [out / "summary.json"] if (out / "summary.json").is_file() else []
    files += [out / RECORDING_FILE] if "recording" in summary else []
    if files:
        lines.append("wrote " + " and ".join(str(f) for f in files))
    return lines


def viewer_lines(summary: dict[str, Any]) -> list[str]:
    """"  live view live0: N viewers admitted, M refused (no_token 2, …)" for each live view
    that admitted viewers by token (one beyond loopback)."""
    lines = []
    for sid, v in summary["services"].items():
        counters = v.get("counters", {})
        if "viewers_admitted" not in counters:
            continue
        refused = {k.split(":", 1)[1]: n for k, n in counters.items()
                   if k.startswith("viewers_refused:")}
        why = ", ".join(f"{k} {n}" for k, n in sorted(refused.items()))
        lines.append(f"  live view {sid}: {counters['viewers_admitted']} viewers admitted, "
                     f"{sum(refused.values())} refused" + (f" ({why})" if why else ""))
    return lines


def coverage_lines(summary: dict[str, Any]) -> list[str]:
    """"  recording: N of M ticks missing (ticks a–b, …)" for each plant whose recording has
    holes, a tick twice or the ticks of a step the stop cut off (each plant of a fleet is
    named); the parts recovered, if any."""
    plants = summary.get("plants", {})
    lines = []
    for pid, p in plants.items():
        cov = p.get("recording")
        if cov and (cov["missing_ticks"] or cov.get("duplicate_ticks")
                    or cov.get("cut_step_ticks")):
            who = f" of {pid}" if len(plants) > 1 else ""
            lines.append(f"  {coverage_text(cov).replace('recording:', f'recording{who}:', 1)}")
    for r in summary.get("recording", {}).get("recovered", []):
        kept = f"; the torn original is kept as {r['torn_copy']}" if r.get("torn_copy") else ""
        lines.append(f"  recovered {r['path']}: its logger did not finish it; rewritten as a "
                     f"complete MCAP with {r['messages']} messages ({r['lost_bytes']} bytes "
                     f"after its last intact record were lost{kept})")
    return lines


def final_line(summary: dict[str, Any], out: Path, code: int) -> str:
    """The one line `dqpid run` ends with when the run did not complete."""
    why = summary.get("failed") or "unknown failure"
    if "recording" in summary:
        kept = ("recording finished" if summary["recording"].get("complete", True) else
                "recording kept up to its last flush, unfinished (`dqpid recover` completes it)")
    elif (out / RECORDING_FILE).exists():
        kept = "recording kept, without a complete learning step"
    else:
        kept = "no recording"
    checkpoints = out / "checkpoints"
    if checkpoints.is_dir() and any(p.is_file() for p in checkpoints.rglob("*.npz")):
        kept += ", checkpoints finished"
    if code > 128:
        how = why[len("stopped "):] if why.startswith("stopped ") else why
        return f"dqpid run: STOPPED {how} ({kept}; exit code {code})"
    logs = f"; logs in {out / 'logs'}" if (out / "logs").is_dir() else ""
    done = (f"; {summary['steps_done']} of {summary['steps']} steps done"
            if "steps_done" in summary and "steps" in summary else "")
    return f"dqpid run: FAILED: {why} (exit code {code}{done}; {kept}{logs})"
