"""examples/first_order_plant.py: it imports nothing of DQPID, its message Structs are the
published schemas, what it sends decodes as DQPID's messages, and it takes its endpoint and
credentials from the run folder (the run end to end: tests/integration/test_external_plant.py).
"""

from __future__ import annotations

import ast
import importlib.util
import json
import signal
import sys
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import msgspec
import pytest

from dqpid.schemas import messages as wire
from dqpid.schemas.scenario import load_scenario, scenario_to_toml

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "first_order_plant.py"


@pytest.fixture(scope="module")
def example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("first_order_plant", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["first_order_plant"] = module  # msgspec resolves the Structs' annotations
    spec.loader.exec_module(module)
    return module


def test_it_imports_only_zenoh_msgspec_numpy_and_the_standard_library() -> None:
    tree = ast.parse(EXAMPLE.read_text(encoding="utf-8"))
    roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}
    roots |= {n.module.split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom) and n.module and n.level == 0}
    assert roots - set(sys.stdlib_module_names) == {"zenoh", "msgspec", "numpy"}


def test_its_structs_are_the_published_schemas(example: ModuleType, tmp_path: Path) -> None:
    example.check_schemas(REPO / "docs" / "schemas")  # raises SystemExit on a difference
    changed = json.loads((REPO / "docs" / "schemas" / "GainCommand.json").read_text())
    changed["properties"]["gains"]["maxItems"] = 99
    for name in ("PlantState", "StepResult", "Heartbeat", "Lifecycle", "RunControl"):
        (tmp_path / f"{name}.json").write_bytes((REPO / "docs/schemas" / f"{name}.json")
                                                .read_bytes())
    (tmp_path / "GainCommand.json").write_text(json.dumps(changed))
    with pytest.raises(SystemExit, match="GainCommand differs from"):
        example.check_schemas(tmp_path)


def test_what_it_sends_decodes_as_dqpid_messages(example: ModuleType) -> None:
    sc = msgspec.to_builtins(load_scenario(REPO / "scenarios" / "first-order.toml"))
    loop = example.PiLoop(sc, seed=1, index=0)
    loop.gains = example.np.array([1.0, 0.5, 0.8, 0.3])
    rows = [loop.tick() for _ in range(10)]
    result = example.StepResult(
        plant_id="plant0", step=1, t_ns=10**9, y=example.floats(rows[-1]["y_filt"]),
        ref=example.floats(rows[-1]["ref"]), ref_step=example.floats(rows[0]["ref"]),
        e_start=example.floats(rows[0]["ref"]),
        e_ticks=tuple(example.floats(r["ref"] - r["y_filt"]) for r in rows))
    got = wire.decode_message(example.encode(result), wire.StepResult)
    assert got.e_ticks == result.e_ticks and got.observation().e_ticks.shape == (10, 2)
    with pytest.raises(msgspec.ValidationError):  # a NaN never leaves the plant
        example.encode(msgspec.structs.replace(result, y=(float("nan"), 0.0)))


def test_a_pi_tick_tracks_the_set_point(example: ModuleType) -> None:
    sc = msgspec.to_builtins(load_scenario(REPO / "scenarios" / "first-order.toml"))
    loop = example.PiLoop(sc, seed=1, index=0)
    loop.gains = example.np.array([1.0, 2.0, 0.5, 2.0])
    for _ in range(300):  # 30 s of the first segment (0.3 m/s, -0.2 rad/s)
        row = loop.tick()
    assert abs(row["y_filt"][0] - 0.3) < 0.03 and abs(row["y_filt"][1] + 0.2) < 0.03


def test_an_integral_time_pi_tick_is_the_authors_law(example: ModuleType) -> None:
    sc = msgspec.to_builtins(load_scenario(REPO / "scenarios" / "first-order.toml"))
    sc["agent"]["gain_param"] = "ti"
    loop = example.PiLoop(sc, seed=1, index=0)
    assert loop.tick()["u"].tolist() == [0.0, 0.0]  # no gains yet: Kp = 0, Ti = 0 does nothing
    assert loop.vet((1.0, 0.0, 1.0, 0.5), 50.0) == "gains_out_of_range"
    loop.gains = example.np.array([2.0, 0.5, 1.0, 0.25])
    e0 = loop.ref_at(loop.tick_no * loop.dt_s) - loop.y
    u0 = loop.u + 2.0 * (e0 - loop.e1) + 2.0 * 0.1 / 0.5 * loop.e1
    u_max = loop.u_max[0]
    assert loop.tick()["u"][0] == pytest.approx(min(max(u0[0], -u_max), u_max))


def first_order(**plant: object) -> dict[str, Any]:
    """first-order.toml as the run folder's scenario.toml reads (plain TOML values)."""
    sc: dict[str, Any] = msgspec.to_builtins(load_scenario(REPO / "scenarios" /
                                                           "first-order.toml"))
    sc["plant"].update(plant)
    return sc


def test_it_runs_one_lag_per_tuned_dof_with_each_dofs_set_point(example: ModuleType) -> None:
    sc = first_order(dofs=["v_x", "v_z", "w_z"])
    sc["timing"]["u_max"] = [0.8, 0.5, 0.8]
    sc["agent"]["gain_form"] = "pid"
    sc["setpoint"]["schedule"] = [{"t_s": 0.0, "v_x": 0.3, "w_z": -0.2, "v_z": 0.1},
                                  {"t_s": 1.0, "v_x": 0.5, "w_z": 0.3}]  # v_z left out: 0
    loop = example.PiLoop(sc, seed=1, index=0)
    assert loop.dofs == ("v_x", "v_z", "w_z") and loop.gains.shape == (9,)
    loop.gains = example.np.array([1.0, 2.0, 0.0] * 3)
    rows = [loop.tick() for _ in range(11)]
    assert rows[0]["ref"].tolist() == [0.3, 0.1, -0.2]
    assert rows[10]["ref"].tolist() == [0.5, 0.0, 0.3]
    for name in ("y_raw", "y_filt", "u"):
        assert rows[-1][name].shape == (3,)
    assert rows[-1]["pose"][2] > 0.0  # climbing: v_z moves z


def test_a_scenario_tuning_one_dof_gets_vectors_of_one_value(example: ModuleType) -> None:
    sc = first_order(dofs=["v_x"])
    sc["timing"]["u_max"] = [0.8]
    sc["setpoint"]["schedule"] = [{"t_s": 0.0, "v_x": 0.3, "w_z": 0.0}]
    loop = example.PiLoop(sc, seed=1, index=0)
    loop.gains = example.np.array([1.0, 2.0])
    for _ in range(300):
        row = loop.tick()
    assert row["y_filt"].shape == (1,) and abs(row["y_filt"][0] - 0.3) < 0.03
    assert loop.vet((1.0, 2.0, 1.0, 2.0), 50.0) == "gains_wrong_length"


def test_without_plant_dofs_it_tunes_v_x_and_w_z_and_refuses_a_bad_list(
    example: ModuleType,
) -> None:
    sc = first_order()
    del sc["plant"]["dofs"]  # the run folder's file leaves the default out
    assert example.tuned_dofs(sc) == ("v_x", "w_z")
    for bad in (["w_z", "v_x"], ["v_q"], [], ["v_x", "v_x"]):
        with pytest.raises(SystemExit, match="expected a subset of"):
            example.tuned_dofs(first_order(dofs=bad))


@pytest.mark.parametrize(("detail", "caught", "code", "said"), [
    ("", [], 0, "the run completed"),
    ("agent/agent0 stopped the run: x", [], 1, "the run stopped: agent/agent0 stopped the run: x"),
    (None, [signal.SIGINT], 130, "stopped by SIGINT before the run ended"),
    (None, [signal.SIGTERM], 143, "stopped by SIGTERM before the run ended"),
    ("", [signal.SIGTERM], 0, "the run completed"),  # the run's stop came first
])
def test_its_exit_code_and_last_words_say_how_the_run_ended(
    example: ModuleType, detail: str | None, caught: list[int], code: int, said: str,
) -> None:
    node = SimpleNamespace(stop_detail=detail, caught=caught)
    assert example.PlantNode.exit_code(node) == code
    assert example.PlantNode.outcome(node) == said


def write_run_dir(tmp_path: Path, credentials: Mapping[str, object] | None) -> Path:
    scenario = load_scenario(REPO / "scenarios" / "first-order.toml")
    (tmp_path / "scenario.toml").write_text(scenario_to_toml(scenario))
    (tmp_path / "pids.json").write_text(json.dumps(
        {"run_id": "r1", "hub": "tcp/127.0.0.1:7001", "state": "starting", "services": {}}))
    if credentials is not None:
        (tmp_path / "credentials.json").write_text(json.dumps(credentials))
    return tmp_path


def test_without_credentials_it_connects_to_the_hub_of_pids_json(example: ModuleType,
                                                                 tmp_path: Path) -> None:
    from dqpid.schemas.scenario import scenario_digest

    bus = example.read_run_dir(write_run_dir(tmp_path, None), "plant0", 1.0)
    assert (bus["run"], bus["hub"], bus["mode"], bus["user"]) == ("r1", "tcp/127.0.0.1:7001",
                                                                  "peer", None)
    assert bus["sha256"] == scenario_digest(load_scenario(tmp_path / "scenario.toml"))


def test_with_credentials_it_logs_in_as_its_role(example: ModuleType, tmp_path: Path) -> None:
    creds = {"hub": "tls/127.0.0.1:7002", "tls": {"root_ca_certificate": "/x/ca.pem"},
             "roles": {"plant0": {"user": "p0", "password": "s3cret"},
                       "agent0": {"user": "a0", "password": "other"}}}
    bus = example.read_run_dir(write_run_dir(tmp_path, creds), "plant0", 1.0)
    assert (bus["hub"], bus["user"], bus["password"], bus["ca"]) == (
        "tls/127.0.0.1:7002", "p0", "s3cret", "/x/ca.pem")
    cfg = json.loads(str(example.zenoh_config(bus)))
    assert cfg["transport"]["auth"]["usrpwd"]["user"] == "p0"
    assert cfg["transport"]["auth"]["usrpwd"]["password"] == "s3cret"
    assert cfg["transport"]["link"]["tls"]["root_ca_certificate"] == "/x/ca.pem"
    assert cfg["connect"]["endpoints"] == ["tls/127.0.0.1:7002"]
    with pytest.raises(SystemExit, match="has no role 'plant1'"):
        example.read_run_dir(tmp_path, "plant1", 1.0)


def test_the_ca_of_a_copied_run_folder_is_found_next_to_its_credentials(
    example: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    creds = {"hub": "tls/10.0.0.1:7002", "tls": {"root_ca_certificate": "tls/ca.pem"},
             "roles": {"plant0": {"user": "p0", "password": "s3cret"}}}
    run_dir = write_run_dir(tmp_path, creds)
    monkeypatch.chdir("/")  # started from anywhere but the run folder
    assert example.read_run_dir(run_dir, "plant0", 1.0)["ca"] == str(run_dir / "tls" / "ca.pem")


def test_a_run_started_elsewhere_is_joined_by_its_id_and_endpoint(example: ModuleType,
                                                                  tmp_path: Path) -> None:
    write_run_dir(tmp_path, None)
    (tmp_path / "pids.json").unlink()  # `dqpid run --external` writes none
    bus = example.read_run_dir(tmp_path, "plant0", 1.0, "first-order", "tcp/10.0.0.1:7447")
    assert (bus["run"], bus["hub"], bus["mode"]) == ("first-order", "tcp/10.0.0.1:7447", "peer")
    with pytest.raises(SystemExit, match="--run needs --connect"):
        example.read_run_dir(tmp_path, "plant0", 1.0, "first-order")


def test_it_waits_for_a_run_and_then_says_so(example: ModuleType, tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match=r"no run is starting in .* after 0.2 s"):
        example.read_run_dir(tmp_path, "plant0", 0.2)
    # The folder of a finished run: the plant waits for the next one, and says what it found.
    (tmp_path / "pids.json").write_text(json.dumps({"run_id": "r", "hub": "tcp/127.0.0.1:1",
                                                    "state": "finished"}))
    with pytest.raises(SystemExit, match=r"no run is starting in .* \(its pids.json is of a "
                                         r"run that is over: finished\) after 0.2 s"):
        example.read_run_dir(tmp_path, "plant0", 0.2)


def role_file(folder: Path, name: str, user: str, ca: str | None) -> Path:
    """A credentials file of one role, as `dqpid run` writes credentials-plant0.json."""
    path = folder / name
    path.write_text(json.dumps({"hub": "tls/10.0.0.1:7447",
                                "roles": {"plant0": {"user": user, "password": "pw",
                                                     "kind": "plant"}},
                                "tls": None if ca is None else {"root_ca_certificate": ca},
                                "token": "00", "live_token": ""}))
    return path


def test_in_a_run_folder_the_plants_own_role_file_comes_first(example: ModuleType,
                                                              tmp_path: Path) -> None:
    every = {"hub": "tls/10.0.0.1:7447", "tls": {"root_ca_certificate": "tls/ca.pem"},
             "roles": {"plant0": {"user": "from-every", "password": "x"}}}
    run_dir = write_run_dir(tmp_path, every)
    assert example.read_run_dir(run_dir, "plant0", 1.0)["user"] == "from-every"
    role_file(run_dir, "credentials-plant0.json", "from-own", "tls/ca.pem")
    bus = example.read_run_dir(run_dir, "plant0", 1.0)
    assert (bus["user"], bus["ca"]) == ("from-own", str(run_dir / "tls" / "ca.pem"))


def test_credentials_copied_elsewhere_are_read_with_their_ca_beside_them(
    example: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another machine: the run folder's scenario.toml, one role's file and tls/ca.pem, no
    pids.json; --run names the run, the hub comes from the file."""
    (tmp_path / "copy").mkdir()
    run_dir = write_run_dir(tmp_path / "copy", None)
    (run_dir / "pids.json").unlink()
    creds = role_file(tmp_path, "mine.json", "p0", "tls/ca.pem")
    monkeypatch.chdir("/")
    bus = example.read_run_dir(run_dir, "plant0", 1.0, "lab-1", None, creds)
    assert (bus["run"], bus["hub"], bus["user"], bus["ca"]) == (
        "lab-1", "tls/10.0.0.1:7447", "p0", str(tmp_path / "tls" / "ca.pem"))
    with pytest.raises(SystemExit, match=r"mine.json has no role 'plant1' \(it has plant0\)"):
        example.read_run_dir(run_dir, "plant1", 1.0, "lab-1", None, creds)
    with pytest.raises(SystemExit, match=r"cannot read the credentials .*missing\.json"):
        example.read_run_dir(run_dir, "plant0", 1.0, "lab-1", None, tmp_path / "missing.json")


def test_main_takes_a_credentials_file(example: ModuleType, tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "run").mkdir()
    run_dir = write_run_dir(tmp_path / "run", None)
    creds = role_file(tmp_path, "c.json", "p0", None)
    seen: list[dict[str, object]] = []

    def refuse(bus: dict[str, object]) -> None:
        seen.append(bus)
        raise SystemExit(1)
    monkeypatch.setattr(example, "open_session", refuse)
    with pytest.raises(SystemExit):
        example.main(["--run-dir", str(run_dir), "--credentials", str(creds)])
    assert (seen[0]["user"], seen[0]["hub"]) == ("p0", "tls/10.0.0.1:7447")


def test_a_hub_it_cannot_reach_is_one_line_naming_the_endpoint_and_the_causes(
    example: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bus = example.read_run_dir(write_run_dir(tmp_path, None), "plant0", 1.0)
    cfg = json.loads(str(example.zenoh_config(bus)))
    assert cfg["connect"]["exit_on_failure"] is True  # else a peer retries unheard forever

    def unreachable(cfg: object) -> None:
        raise example.zenoh.ZError("Unable to connect to any of [Single(tls/10.0.0.1:7447)]!"
                                   "  at /src/zenoh/orchestrator.rs:447.")
    monkeypatch.setattr(example.zenoh, "open", unreachable)
    for hub, tls in (("tcp/127.0.0.1:7001", False), ("tls/10.0.0.1:7447", True)):
        with pytest.raises(SystemExit) as exc, example.open_session({**bus, "hub": hub}):
            pass
        line = str(exc.value.code)
        assert "\n" not in line and ".rs:" not in line
        assert line.startswith(f"first_order_plant: cannot connect to {hub} (Unable to connect")
        assert "no router listening there" in line and "an earlier run" in line
        assert ("tls/ca.pem" in line) is tls


def test_without_the_schemas_next_to_it_the_error_names_the_option(example: ModuleType,
                                                                   tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match=r"cannot read the schema .*PlantState.json: .*"
                                         r"\(give --schemas DIR"):
        example.check_schemas(tmp_path)
