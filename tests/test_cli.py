"""The `dqpid` command as a user meets it: help, scenario mistakes, compare."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from dqpid.analysis.compare import STANDARD_VARIANTS
from dqpid.cli import main
from dqpid.cli_common import format_summary
from dqpid.cli_run import live_view_line

ROOT = Path(__file__).parents[1]


def dqpid(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "dqpid", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT, check=False)


@pytest.mark.parametrize("command", ["sim", "run", "compare", "report", "recover", "service",
                                     "bench"])
def test_every_sub_command_has_help(command: str) -> None:
    out = dqpid(command, "--help")
    assert out.returncode == 0
    assert "usage: dqpid" in out.stdout


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('name = "x"\nbogus = 1\n', "bogus"),  # unknown key
        ('name = "x"\n[agent]\ngamma = "high"\n', "$.agent.gamma"),  # wrong type
        ('name = "x"\n[agent]\ngamma = 1.5\n', "$.agent.gamma"),  # out of range
        ('name = "x"\n[plant]\nkind = "tractor"\n', "$.plant.kind"),  # unknown plant
        ('name = "x"\nsteps = [\n', "not valid TOML"),  # not TOML
        ('name = "x"\nsteps = 18446744073709551616\n', "$.steps: must be in [1, 10000000]"),
        ('name = "x"\nsteps = 0\n', "$.steps"),
        ('name = "../../x"\n', "$.name"),  # would put runs/<name> outside runs/
        ('name = ".."\n', "$.name"),
        ('name = "a/b"\n', "$.name"),
    ],
)
@pytest.mark.parametrize("command", ["sim", "run"])
def test_scenario_mistakes_give_one_line_and_exit_code_2(
    tmp_path: Path, text: str, fragment: str, command: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = dqpid(command, str(path), "--out", str(tmp_path / "out"))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert str(path) in lines[0] and fragment in lines[0]
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("command", ["sim", "run"])
def test_a_scenario_that_is_not_utf8_is_one_line(tmp_path: Path, command: str) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\u00e9"\n'.encode("latin-1"))
    out = dqpid(command, str(path), "--out", str(tmp_path / "out"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == f"dqpid: {path}: not UTF-8 text (byte 0xe9 at offset 11): " \
                                 "a scenario is a TOML file"


@pytest.mark.parametrize("command", ["sim", "run"])
def test_an_out_folder_under_a_file_is_a_usage_error(tmp_path: Path, command: str) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    out = dqpid(command, "scenarios/husky.toml", "--steps", "2", "--out", str(blocker / "out"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == f"dqpid: --out {blocker / 'out'}: {blocker} is a file, not a " \
                                 "folder"


def test_missing_scenario_file(tmp_path: Path) -> None:
    out = dqpid("sim", str(tmp_path / "nope.toml"))
    assert out.returncode == 2
    assert "not found" in out.stderr and "Traceback" not in out.stderr


def test_compare_runs_every_standard_variant(tmp_path: Path) -> None:
    out = dqpid("compare", "scenarios/husky.toml", "--seeds", "2", "--steps", "3",
                "--workers", "2", "--out", str(tmp_path), timeout=300)
    assert out.returncode == 0, out.stderr
    rows = [line.split("|")[1].strip() for line in out.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| variant")]
    assert sorted(set(rows)) == sorted(STANDARD_VARIANTS)
    data = json.loads((tmp_path / "compare.json").read_text())
    assert set(data["aggregate"]) == set(STANDARD_VARIANTS)
    for runs in data["runs"].values():
        assert [r["seed"] for r in runs] == [1, 2]
        assert all(r["steps"] == 3 for r in runs)
    assert "IAE in m (v_*) or rad (w_*), RMSE in m/s or rad/s" in out.stdout
    assert "is not among the variants" not in out.stdout  # both references ran


def test_compare_says_why_a_ratio_column_is_empty(tmp_path: Path) -> None:
    out = dqpid("compare", "scenarios/husky.toml", "--seeds", "1", "--steps", "3",
                "--variants", "recommended,fixed-initial", "--out", str(tmp_path), timeout=120)
    assert out.returncode == 0, out.stderr
    rows = [ln.split("|") for ln in out.stdout.splitlines() if ln.startswith("| recommended")]
    assert rows and all(r[-2].strip() == "–" for r in rows)  # IAE / fixed-tuned
    assert ("IAE / fixed-tuned –: fixed-tuned is not among the variants (add it to --variants "
            "for that ratio)") in out.stdout
    assert "IAE / fixed-initial –" not in out.stdout


@pytest.mark.parametrize(("command", "fragment"), [
    ("sim", "plant kind 'external' has no simulator here: only `dqpid run` takes it"),
    ("compare", "$.plant.kind: compare runs simulated plants; an 'external' plant joins"),
])
def test_an_external_plant_is_refused_where_there_is_no_run_to_join(
        command: str, fragment: str, tmp_path: Path) -> None:
    out = dqpid(command, "scenarios/first-order.toml", "--steps", "2", "--out", str(tmp_path),
                *(["--seeds", "1"] if command == "compare" else []))
    assert out.returncode == 2
    errors = [line for line in out.stderr.splitlines() if line.startswith("dqpid: ")]
    assert len(errors) == 1 and fragment in errors[0], out.stderr
    assert "Traceback" not in out.stderr
    assert out.stdout == ""  # nothing said of a run that does not start


def test_unknown_compare_variant_is_a_usage_error() -> None:
    out = dqpid("compare", "scenarios/husky.toml", "--variants", "recommended,best")
    assert out.returncode == 2
    assert "best" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["sim", "scenarios/husky.toml", "--seed", "-1"], "--seed: must be an integer >= 0"),
        (["run", "scenarios/husky.toml", "--steps", "0"], "--steps: must be an integer > 0"),
        (["sim", "scenarios/husky.toml", "--steps", "20000000"],
         "--steps: must be at most 10000000 (MAX_STEPS), got 20000000"),
        (["compare", "scenarios/husky.toml", "--steps", "20000000"], "--steps: must be at most"),
        (["compare", "scenarios/husky.toml", "--seeds", "0"], "--seeds: must be an integer > 0"),
        (["compare", "scenarios/husky.toml", "--workers", "-1"], "--workers: must be an integer"),
        (["compare", "scenarios/husky.toml", "--variants", ""], "an empty variant name"),
        (["compare"], "needs a SCENARIO file"),
        (["run", "scenarios/husky.toml", "--external", "--run-id", "x", "--connect", "foo"],
         "--connect: expected an endpoint like tcp/"),
        (["service", "router", "--listen", "foo"], "--listen: expected an endpoint like tcp/"),
        (["service", "agent", "--connect", "tcp/10.0.0.1"], "--connect: expected an endpoint"),
    ],
)
def test_bad_flags_are_usage_errors_naming_the_flag(args: list[str], fragment: str) -> None:
    out = dqpid(*args, timeout=60)
    assert out.returncode == 2, out.stderr
    assert fragment in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("command", ["sim", "run"])
def test_an_out_path_that_is_a_file_is_refused_before_any_work(
    tmp_path: Path, command: str
) -> None:
    path = tmp_path / "a-file"
    path.write_text("mine\n")
    out = dqpid(command, "scenarios/husky.toml", "--out", str(path), timeout=60)
    assert out.returncode == 2
    assert f"--out {path}: exists and is not a folder" in out.stderr
    assert "Traceback" not in out.stderr and "sim time" not in out.stdout
    assert path.read_text() == "mine\n"


def test_compare_lists_its_variants_and_dqpid_its_version() -> None:
    from dqpid import __version__
    from dqpid.analysis.compare import SWEEP_VARIANTS

    out = dqpid("compare", "--list")
    assert out.returncode == 0, out.stderr
    listed = {line.split()[0] for line in out.stdout.splitlines() if line.startswith("  ")}
    assert listed == set(STANDARD_VARIANTS) | set(SWEEP_VARIANTS)
    version = dqpid("--version")
    assert (version.returncode, version.stdout.strip()) == (0, f"dqpid {__version__}")


def test_run_options_are_refused_when_the_agents_read_their_own_scenario(tmp_path: Path) -> None:
    path = tmp_path / "lab.toml"
    path.write_text('name = "lab"\n[services]\nremote_agents = true\n'
                    'router = "tcp/127.0.0.1:7447"\nrun_id = "lab-1"\n')
    out = dqpid("run", str(path), "--steps", "40", "--seed", "3", "--out", str(tmp_path / "o"))
    assert out.returncode == 2
    assert ("--seed, --steps would change only this machine's copy of the scenario; its remote "
            "agents read their own") in out.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag", ["--prepare", "--external"])
def test_against_is_refused_where_no_run_is_started_here(tmp_path: Path, flag: str) -> None:
    out = dqpid("run", "scenarios/husky.toml", flag, "--run-id", "lab-1", "--against",
                "fixed-initial", "--out", str(tmp_path / "o"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert (f"--against is not taken with {flag} (the run's services are started elsewhere); "
            "compare with `dqpid sim SCENARIO --baseline fixed-initial`") in out.stderr
    assert not (tmp_path / "o").exists()


def test_a_service_that_finds_nothing_where_it_connects_says_so_in_one_line() -> None:
    from dqpid.bus import free_tcp_port

    out = dqpid("service", "agent", "--scenario", "scenarios/husky.toml", "--mode", "client",
                "--connect", f"tcp/127.0.0.1:{free_tcp_port()}", timeout=60)
    assert out.returncode == 1, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith("dqpid service agent: cannot open Zenoh session: Unable to connect")
    assert "is a Zenoh router or peer listening there" in line and ".rs:" not in line


def test_sim_into_a_distributed_runs_folder_keeps_that_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    for name in ("pids.json", "run.mcap", "summary.json"):
        (out / name).write_text(f"earlier {name}")
    done = dqpid("sim", "scenarios/husky.toml", "--steps", "2", "--quiet", "--record",
                 "--out", str(out))
    assert done.returncode == 0, done.stderr
    (aside,) = out.glob("previous-*")
    assert (aside / "run.mcap").read_text() == "earlier run.mcap"
    assert json.loads((out / "summary.json").read_text())["steps"] == 2
    assert f"dqpid sim: moved the earlier run's files in {out} to {aside}" in done.stdout
    assert (f"wrote {out / 'summary.json'}, {out / 'trace.npz'} and {out / 'run.mcap'}"
            in done.stdout)


def test_a_second_sim_into_the_same_folder_keeps_the_first(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    for steps in ("2", "3"):
        done = dqpid("sim", "scenarios/husky.toml", "--steps", steps, "--quiet", "--out", str(out))
        assert done.returncode == 0, done.stderr
    (aside,) = out.glob("previous-*")
    assert json.loads((aside / "summary.json").read_text())["steps"] == 2
    assert (aside / "trace.npz").is_file()
    assert json.loads((out / "summary.json").read_text())["steps"] == 3


def _segment(v_x: float | None, w_z: float | None, w_z_stepped: bool) -> dict[str, Any]:
    return {"v_x": {"stepped": True, "settling_time_s": v_x},
            "w_z": {"stepped": w_z_stepped, "settling_time_s": w_z}}


def test_the_summary_says_how_many_steps_settled_and_never_shows_a_mean_of_none_settled() -> None:
    per_dof = {"v_x": 0.1, "w_z": 0.2}
    metrics = {"rmse": per_dof, "rmse_final": per_dof, "iae": per_dof,
               # v_x: 2 steps, neither settled (each counted as its 5 s); w_z never stepped
               "settling_time_s": {"v_x": 5.0, "w_z": None},
               "overshoot": {"v_x": 0.25, "w_z": None},
               "segments": [_segment(None, None, False), _segment(None, None, False)]}
    summary = {"scenario": "s", "seed": 1, "steps": 10, "sim_time_s": 10.0, "wall_time_s": 1.0,
               "metrics": metrics, "metrics_raw": metrics}
    rows = {line[:19].strip(): line[19:].split() for line in format_summary(summary).splitlines()
            if line.startswith("  ")}
    assert rows["steps settled"] == ["0", "of", "2", "no", "step"]
    assert rows["settling [s] mean"] == ["unsettled", "—"]
    assert rows["overshoot [frac]"] == ["0.250", "—"]
    metrics["segments"][1] = _segment(1.5, 0.5, True)
    metrics["settling_time_s"] = {"v_x": 3.25, "w_z": 0.5}
    rows = {line[:19].strip(): line[19:].split() for line in format_summary(summary).splitlines()
            if line.startswith("  ")}
    assert rows["steps settled"] == ["1", "of", "2", "1", "of", "1"]
    assert rows["settling [s] mean"] == ["3.25", "0.50"]
    assert "steps 10  " in format_summary(summary)
    assert "steps 4 of 10  " in format_summary({**summary, "steps_done": 4})  # stopped early
    # The plant simulated the step of the last command (StepResults 0..5), unseen by the learner.
    ran = {"plant0": {"step_results_recorded": 6}}
    assert "steps 4 of 10 (the plant ran 5)  " in format_summary(
        {**summary, "steps_done": 4, "plants": ran})
    assert "steps 5 of 10  " in format_summary({**summary, "steps_done": 5, "plants": ran})
    fleet = format_summary({**summary, "plants": {"plant0": {}, "plant1": {}}})
    assert "metrics of plant0/agent0, one of 2 plant/agent pairs" in fleet


def test_run_refuses_a_scenario_a_run_must_not_start_with_before_printing_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    from dqpid.cli import main

    path = tmp_path / "hang.toml"
    path.write_text('name = "x"\n[services]\nhang_timeout_s = 2.0\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == f"dqpid: {path}: $.services.hang_timeout_s: must be 0 (not watched) or >= 5 s, " \
                  "got 2\n"


def test_the_cli_offers_the_in_process_runners_baselines() -> None:
    from typing import get_args

    from dqpid.cli import BASELINES
    from dqpid.inprocess import Baseline

    assert get_args(Baseline) == BASELINES


def test_the_live_view_line_names_the_url_to_open_and_never_the_token() -> None:
    out = Path("runs/x")
    assert live_view_line("8765", out, insecure=False) == (
        "live view: in Foxglove, Open connection -> Foxglove WebSocket -> ws://127.0.0.1:8765")
    beyond = live_view_line("0.0.0.0:8765", out, insecure=False)
    # Bound to every address: the line names one a viewer can open, the machine's name.
    assert f"wss://{socket.gethostname()}:8765/?token=<live_token>" in beyond
    assert str(out / "credentials.json") in beyond and str(out / "tls" / "ca.pem") in beyond
    assert live_view_line("[fd00::2]:8765", out, insecure=True).endswith(
        "ws://[fd00::2]:8765 (open to anyone who reaches it: --insecure)")


def test_a_host_name_that_names_only_loopback_gets_a_hint_to_name_an_address(
        monkeypatch: pytest.MonkeyPatch) -> None:
    out = Path("runs/x")
    monkeypatch.setattr(socket, "gethostname", lambda: "lab-pc")

    def resolve(addresses: list[str]) -> None:
        monkeypatch.setattr(socket, "getaddrinfo", lambda host, port: [
            (socket.AF_INET, socket.SOCK_STREAM, 6, "", (a, 0)) for a in addresses])

    resolve(["127.0.0.1"])  # e.g. an /etc/hosts line "127.0.0.1 lab-pc"
    line = live_view_line("0.0.0.0:8765", out, insecure=False)
    assert "wss://lab-pc:8765/?token=<live_token>" in line
    assert line.endswith("; lab-pc names only loopback on this machine: for a viewer elsewhere, "
                         "name one of its addresses (--live ADDRESS:8765))")
    resolve(["127.0.0.1", "192.0.2.7"])
    assert "names only loopback" not in live_view_line("0.0.0.0:8765", out, insecure=False)


def test_against_with_a_plant_of_ones_own_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["run", "scenarios/first-order.toml", "--steps", "2", "--against",
                 "fixed-initial", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "plant kind 'external' has none here" in err[0]
    assert not out.exists()  # nothing was started


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_stop_signal_in_dqpid_sim_writes_what_ran(tmp_path: Path, sig: str, code: int) -> None:
    """Ctrl-C (130) or SIGTERM (143, as a container stop sends): the steps run are kept."""
    import json
    import signal

    out = tmp_path / "sim"
    proc = subprocess.Popen([sys.executable, "-m", "dqpid", "sim", "scenarios/husky.toml",
                             "--steps", "2000", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    for line in proc.stdout:  # the first progress line: learning steps are running
        if line.strip().startswith("step"):
            break
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    summary = json.loads((out / "summary.json").read_text())
    done = summary["steps_done"]
    assert 200 <= done < 2000  # the progress line came at step 200, the signal after it
    assert err.strip().splitlines()[-1] == (f"dqpid: stopped by {sig} after {done} of 2000 "
                                            "steps (the files cover those steps)")
    assert (out / "trace.npz").is_file() and "Traceback" not in err


def test_a_comparison_says_when_one_side_ran_the_relay_prefix_and_keeps_its_columns() -> None:
    from dqpid.baseline_comparison import comparison_lines

    per = {"v_x": 1.0, "w_z": 2.0}
    cmp = {"baseline": "fixed-autotune", "iae": per, "baseline_iae": per,
           "ratio": {"v_x": 1.0, "w_z": 1.0}, "prefix_s": 0.0, "baseline_prefix_s": 80.0}
    lines = comparison_lines(cmp)
    assert lines[3].startswith("  IAE baseline      ") and len(lines[3]) == len(lines[2])
    assert lines[2].endswith("   [m | rad]") and not lines[4].endswith("]")  # IAE's unit only
    assert lines[-1] == ("  note: fixed-autotune's IAE includes its 80 s relay autotune prefix "
                         "and the other's does not: they cover different spans")
    same = comparison_lines({**cmp, "baseline": "fixed-initial", "prefix_s": 80.0})
    assert same[3].startswith("  IAE fixed-initial ") and "note" not in same[-1]
    assert "this run's IAE includes" in comparison_lines({**cmp, "prefix_s": 80.0,
                                                          "baseline_prefix_s": 0.0})[-1]


def test_fixed_initial_after_an_autotune_start_holds_the_autotune_gains() -> None:
    import msgspec

    from dqpid.inprocess import run_inprocess
    from dqpid.schemas.scenario import load_scenario, with_overrides

    base = with_overrides(load_scenario("scenarios/husky.toml"), steps=5)
    tuned = msgspec.structs.replace(base, agent=msgspec.structs.replace(
        base.agent, initial_gains="autotune"))
    held = run_inprocess(tuned, baseline="fixed-initial").summary
    autotune = run_inprocess(tuned, baseline="fixed-autotune").summary
    assert held["autotune"]["gains"] == autotune["autotune"]["gains"]
    assert held["metrics"]["iae"] == autotune["metrics"]["iae"]
    random_start = run_inprocess(base, baseline="fixed-initial").summary
    assert "autotune" not in random_start or not random_start["autotune"]


def test_the_summary_shows_the_autotune_start_and_what_the_no_harm_guard_did() -> None:
    per = {"v_x": 0.1, "w_z": 0.2}
    metrics = {"rmse": per, "rmse_final": per, "iae": per, "settling_time_s": per,
               "overshoot": per, "segments": []}
    gains = [1.0, 2.0, 3.0, 4.0]
    summary = {"scenario": "s", "seed": 1, "steps": 10, "sim_time_s": 90.0, "wall_time_s": 1.0,
               "metrics": metrics, "metrics_raw": metrics,
               "autotune": {"t1_s": 80.0, "ticks": 800, "gains": [7.5, 38.9, 8.6, 44.4]},
               "agent": {"final_gains": gains, "no_harm": {
                   "reverts": [2, 4], "promotions": [2, 1], "restores": [0, 0],
                   "changes": [1, 1], "incumbent": [2.3, 5.7, 1.1, 3.3]}}}
    text = format_summary(summary)
    assert "autotune relay experiment 0–80 s (counted in the IAE); learning time starts at 80 s" \
        in text
    assert "  autotune gains    v_x kp 7.500 ki 38.900   w_z kp 8.600 ki 44.400" in text
    assert ("  no-harm guard     reverts 2 / 4  promotions 2 / 1  restores 0 / 0  changes 1 / 1"
            " (per learner: v_x / w_z)") in text
    assert "  incumbent gains   v_x kp 2.300 ki 5.700   w_z kp 1.100 ki 3.300" in text
    joint = {k: v[:1] for k, v in summary["agent"]["no_harm"].items() if k != "incumbent"}
    text = format_summary({**summary, "agent": {"final_gains": gains, "no_harm": joint}})
    assert "changes 1 (one learner, all DOFs)" in text  # factoring = "joint"
    plain = format_summary({**summary, "autotune": None, "agent": {"final_gains": gains}})
    assert "autotune" not in plain and "no-harm" not in plain and "incumbent" not in plain


def test_notes_name_plant_changes_a_run_never_reaches_and_no_harm_on_random_gains() -> None:
    import msgspec

    from dqpid.cli_common import scenario_notes
    from dqpid.schemas.scenario import load_scenario, with_overrides

    adapt = load_scenario("scenarios/husky-adapt.toml")  # a delay change at 380 s
    assert scenario_notes(adapt) == []
    (note,) = scenario_notes(with_overrides(adapt, steps=300))
    assert note == ("note: 1 plant change(s) come after the run's 300 steps (300 s of learning "
                    "time) and are not reached: delay 2 ticks at 380 s")
    guarded = msgspec.structs.replace(adapt, agent=msgspec.structs.replace(adapt.agent,
                                                                           no_harm=True))
    (note,) = scenario_notes(guarded)
    assert "no_harm guards the gains a run starts from" in note
    warm = msgspec.structs.replace(guarded, agent=msgspec.structs.replace(
        guarded.agent, initial_gains="autotune"))
    assert scenario_notes(warm) == []


def test_initial_gains_out_of_range_are_named(tmp_path: Path) -> None:
    from dqpid.errors import ConfigError
    from dqpid.schemas.scenario import load_scenario

    path = tmp_path / "s.toml"
    path.write_text('name = "s"\n[agent]\ninitial_gains = [1.0, 60.0, 2.0, -1.0]\n')
    with pytest.raises(ConfigError, match=r"got \[1\] = 60, \[3\] = -1"):
        load_scenario(path)


def test_sim_progress_says_the_sim_time_and_no_learning_start_without_a_prefix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["sim", "scenarios/husky.toml", "--steps", "3", "--out", str(tmp_path)]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  step ")]
    assert [ln.split("  reward")[0] for ln in lines] == [
        f"  step     {k}/3 (sim time {k} s)" for k in (1, 2, 3)]


@pytest.mark.parametrize("baseline", ["fixed-initial", "adaptive"])
def test_a_baseline_sim_prints_progress_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], baseline: str,
) -> None:
    """A baseline has no learner: its lines give the step, the sim time (the adaptive tuner's
    relay prefix included) and the baseline's name."""
    assert main(["sim", "scenarios/husky.toml", "--steps", "2", "--baseline", baseline,
                 "--out", str(tmp_path)]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  step ")]
    if baseline == "adaptive":  # it starts from the run's relay autotune: 80 s of prefix
        times = [f"sim time {80 + k} s; learning time starts at 80 s" for k in (1, 2)]
    else:
        times = [f"sim time {k} s" for k in (1, 2)]
    assert lines == [f"  step     {k}/2 ({t})  baseline {baseline}"
                     for k, t in zip((1, 2), times, strict=True)]


def test_ctrl_c_in_an_adaptive_baseline_keeps_the_steps_run(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    import json

    from dqpid.plants.adaptive import AdaptivePiTuner

    retune, calls = AdaptivePiTuner.retune, []

    def interrupted(self: AdaptivePiTuner) -> object:
        calls.append(1)
        if len(calls) == 3:  # as Ctrl-C does during the third step
            raise KeyboardInterrupt
        return retune(self)

    monkeypatch.setattr(AdaptivePiTuner, "retune", interrupted)
    assert main(["sim", "scenarios/husky.toml", "--steps", "5", "--baseline", "adaptive",
                 "--out", str(tmp_path), "--quiet"]) == 130
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps_done"] == 2 and summary["stopped"] == "by SIGINT after 2 of 5 steps"
    assert "Traceback" not in capsys.readouterr().err


def test_the_summary_gives_the_iae_rows_their_own_unit() -> None:
    # The column heads are the velocities' units; an IAE (∫|e| dt) is in m or rad.
    per = {"v_x": 0.1, "v_z": 0.2, "w_z": 0.3}
    metrics = {"rmse": per, "rmse_final": per, "iae": per, "settling_time_s": per,
               "overshoot": per, "segments": []}
    summary = {"scenario": "s", "seed": 1, "steps": 10, "sim_time_s": 10.0, "wall_time_s": 1.0,
               "metrics": metrics, "metrics_raw": metrics, "agent": {}}
    lines = format_summary(summary).splitlines()
    assert "v_x [m/s]   v_z [m/s]   w_z [rad/s]" in lines[2]
    iae = [ln for ln in lines if ln.startswith("  IAE")]
    assert len(iae) == 2 and all(ln.endswith("   [m | m | rad]") for ln in iae)
    assert not any("[m |" in ln for ln in lines if not ln.startswith("  IAE"))


def test_a_run_still_going_is_reported_as_such_and_not_recovered_in_place(
    tmp_path: Path,
) -> None:
    out = tmp_path / "run"
    assert dqpid("sim", "scenarios/husky.toml", "--steps", "2", "--quiet", "--record",
                 "--out", str(out)).returncode == 0
    # The run's supervisor, as run_still_going recognises it: alive, on this host, DQPID's.
    with subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()", "dqpid"],
                          stdin=subprocess.PIPE) as supervisor:
        (out / "pids.json").write_text(json.dumps({
            "run_id": "r-1", "supervisor_pid": supervisor.pid, "state": "running",
            "host": socket.gethostname()}))
        going = dqpid("report", str(out))
        done = dqpid("report", str(out / "run.mcap"))
        # Recovering in place would move aside the file its logger is writing.
        refused = [dqpid("recover", str(p)) for p in (out, out / "run.mcap")]
        copy = dqpid("recover", str(out / "run.mcap"), "--out", str(tmp_path / "copy.mcap"))
        supervisor.communicate(b"")
    for printed in refused:
        assert printed.returncode == 2 and printed.stderr.count("\n") == 1, printed.stderr
        assert "the run r-1 is still going there" in printed.stderr
        assert "recover a copy with --out FILE" in printed.stderr
    assert not list(out.glob("*.torn*"))
    assert copy.returncode == 0, copy.stderr  # reading it is harmless
    for printed in (going, done):
        assert printed.returncode == 0, printed.stderr
        assert (f"  note: the run r-1 is still going there (supervisor pid {supervisor.pid}): "
                "this report covers it up to the last chunk its logger flushed") in printed.stdout
    finished = dqpid("report", str(out))  # its supervisor gone: nothing to say
    assert finished.returncode == 0 and "still going" not in finished.stdout


def test_a_fleet_report_lists_each_pair_its_metrics_block_points_at(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    import types

    import dqpid.analysis.report

    per = {"v_x": 0.1, "w_z": 0.2}
    metrics = {"rmse": per, "rmse_final": per, "iae": per, "settling_time_s": per,
               "overshoot": per, "segments": []}
    pair = {"metrics": {"iae": per}, "skipped_foreign": 3}
    summary = {"scenario": "s", "seed": 1, "steps": 10, "sim_time_s": 10.0, "wall_time_s": 1.0,
               "metrics": metrics, "metrics_raw": metrics, "agent": {},
               "plants": {"plant0": {**pair, "agent": "agent0"},
                          "plant1": {**pair, "agent": "agent1"}}}
    built = types.SimpleNamespace(out=tmp_path / "report", warnings=[], metrics=summary,
                                  html=tmp_path / "report" / "report.html",
                                  metrics_json=tmp_path / "report" / "metrics.json", figures=[])
    monkeypatch.setattr(dqpid.analysis.report, "build_report", lambda *a, **k: built)
    assert main(["report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "one of 2 plant/agent pairs (each pair's IAE is listed below)" in out
    for i in (0, 1):
        assert (f"  plant{i}/agent{i}: IAE v_x 0.1000 m w_z 0.2000 rad, 3 replayed transitions of "
                "other learners it could not map") in out


def test_a_reader_that_stops_reading_ends_the_command_quietly() -> None:
    # `dqpid ... | head`: the pipe's writer exits as on SIGPIPE, with no error line.
    proc = subprocess.Popen([sys.executable, "-m", "dqpid", "compare", "--list"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.close()
    _, err = proc.communicate(timeout=60)
    assert (proc.returncode, err) == (141, b"")


def test_compare_counts_its_runs_in_words(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", "scenarios/husky.toml", "--seeds", "1", "--steps", "2",
                 "--variants", "fixed-initial", "--workers", "1", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "dqpid compare husky: 1 variant x 1 seed"


def test_a_live_view_port_already_held_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    out = tmp_path / "run"
    with socket.socket() as holder:  # another program listens on the port
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        code = main(["run", "scenarios/husky.toml", "--steps", "2", "--insecure",
                     "--live", f"127.0.0.1:{port}", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""  # no URL to a view that never comes
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"dqpid: --live 127.0.0.1:{port}: cannot listen")
    assert not out.exists()
