#!/usr/bin/env python3
"""A plant of your own in a DQPID run: first-order lags behind their own PI loop.

    dqpid run scenarios/first-order.toml --out runs/first-order
    python examples/first_order_plant.py --run-dir runs/first-order      (another terminal)

The scenario says `[plant] kind = "external"`, so `dqpid run` starts the logger, the replay and
the learner and waits for a plant to join; this program is that plant. It imports nothing of
DQPID: only zenoh, msgspec, numpy and the standard library, so it can run on a robot's own
computer. It tunes the scenario's `plant.dofs` (default v_x and w_z; any of the six body
velocities, in their order), one first-order lag each, and every per-DOF vector it sends has
that many values. To drive real hardware, replace `FirstOrderPlant` (apply a command, return
a measurement and a pose); everything else is the protocol of docs/plant-protocol.md.

The run folder tells it where to connect: `pids.json` (the run id and the supervisor's hub
endpoint), the credentials where the run has them (the hub, this plant's user and password, the
TLS root certificate, relative to the file): `credentials-plant<I>.json` (this plant's role
only, the file to copy to another machine) or else `credentials.json` (every role), or the file
`--credentials` names; and `scenario.toml` (the timing, the set points, the gain layout; its
SHA-256 goes into "ready" so the supervisor can tell a plant that read another). On another
machine copy the run folder's `scenario.toml`, `credentials-plant0.json` and `tls/ca.pem` into
a folder of the same layout and add `--run ID` (no pids.json there), and `--schemas` where
docs/schemas is not next to this file. A hub it cannot reach within 10 s is one line and
exit 1.

The messages are msgspec Structs that mirror the published JSON Schemas (docs/schemas/): at
start each Struct's schema is compared with the published file (a mismatch is one line and
exit 2), every message received is decoded through its Struct (msgspec checks the limits),
and every message sent is decoded back through it before it goes out. Bad input is counted by
reason, never raised; SIGTERM and Ctrl-C stop it cleanly. Its last line says why it stopped
(the run's own reason when the run failed); it exits 0 only for a run that completed, 1 for
one that failed or was stopped, 130 or 143 when SIGINT or SIGTERM stopped it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import queue
import re
import signal
import sys
import threading
import time
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import msgspec
import numpy as np
import zenoh

# --- the wire messages (mirrors of docs/schemas/<Tag>.json) -----------------------------------
_MAX = 1.7976931348623157e308
Finite = Annotated[float, msgspec.Meta(ge=-_MAX, le=_MAX)]
Id = Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$(?!\n)")]
Count = Annotated[int, msgspec.Meta(ge=0)]
Text = Annotated[str, msgspec.Meta(max_length=4096)]
PerDof = Annotated[tuple[Finite, ...], msgspec.Meta(max_length=8)]
Gains = Annotated[tuple[Finite, ...], msgspec.Meta(max_length=24)]
State = Literal["starting", "ready", "running", "stopping", "stopped", "failed"]
DEFAULT_DOFS = ("v_x", "w_z")  # the tuned DOFs of a scenario without plant.dofs


class _Wire(msgspec.Struct, frozen=True, kw_only=True, tag_field="type"):
    pass


class PlantState(_Wire, frozen=True, tag="PlantState"):
    plant_id: Id
    tick: Count
    t_ns: Count
    wall_t_ns: Count
    ref: PerDof
    y_raw: PerDof
    y_filt: PerDof
    u: PerDof
    x_m: Finite
    y_m: Finite
    z_m: Finite
    yaw_rad: Finite
    gains: Gains
    roll_rad: Finite | None = None
    pitch_rad: Finite | None = None


class StepResult(_Wire, frozen=True, tag="StepResult"):
    plant_id: Id
    step: Count
    t_ns: Count
    y: PerDof
    ref: PerDof
    ref_step: PerDof
    e_start: PerDof
    e_ticks: Annotated[tuple[PerDof, ...], msgspec.Meta(max_length=10_000)] = ()
    wall_t_ns: Count = 0
    autotune_gains: Gains = ()


class GainCommand(_Wire, frozen=True, tag="GainCommand"):
    agent_id: Id
    plant_id: Id
    step: Count
    gains: Gains
    t_ns: Count
    wall_t_ns: Count = 0


class Heartbeat(_Wire, frozen=True, tag="Heartbeat"):
    service: Id
    id: Id
    seq: Count
    state: State = "running"
    wall_t_ns: Count = 0
    pid: Count = 0


class Lifecycle(_Wire, frozen=True, tag="Lifecycle"):
    service: Id
    id: Id
    state: State
    detail: Text = ""
    wall_t_ns: Count = 0
    scenario_sha256: Text = ""
    version: Text = ""


class RunControl(_Wire, frozen=True, tag="RunControl"):
    action: Literal["start", "stop"]
    run_id: Id
    detail: Text = ""
    wall_t_ns: Count = 0


MESSAGES = (PlantState, StepResult, GainCommand, Heartbeat, Lifecycle, RunControl)
DECODERS: dict[type[msgspec.Struct], msgspec.msgpack.Decoder[Any]] = {
    cls: msgspec.msgpack.Decoder(cls) for cls in MESSAGES}
CONTROL_DECODER = msgspec.msgpack.Decoder(RunControl)
GAINS_DECODER = msgspec.msgpack.Decoder(GainCommand)
ENCODER = msgspec.msgpack.Encoder()


def _bare(schema: Any) -> Any:
    """A JSON Schema without its prose (titles, descriptions), which the mirrors do not copy."""
    if isinstance(schema, dict):
        return {k: _bare(v) for k, v in schema.items()
                if k not in ("title", "description", "$schema")}
    return [_bare(v) for v in schema] if isinstance(schema, list) else schema


def check_schemas(folder: Path) -> None:
    """Each mirror's JSON Schema equals the published one; SystemExit naming the first that
    differs (the protocol changed: update the mirror)."""
    for cls in MESSAGES:
        path = folder / f"{cls.__name__}.json"
        try:
            published = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise SystemExit(f"first_order_plant: cannot read the schema {path}: {exc} "
                             "(give --schemas DIR: docs/schemas of the DQPID checkout)"
                             ) from None
        schema = msgspec.json.schema(cls)
        # Through JSON, as the published file went: a tuple default becomes a list.
        mine = json.loads(msgspec.json.encode(schema["$defs"][schema["$ref"].rsplit("/", 1)[-1]]))
        if _bare(mine) != _bare(published):
            raise SystemExit(f"first_order_plant: {cls.__name__} differs from {path}: "
                             "update the Struct in this file to the published schema")


def floats(a: Any) -> tuple[float, ...]:
    """An array as wire floats (msgspec encodes Python floats, not numpy's)."""
    return tuple(float(x) for x in np.ravel(a))


def encode(msg: msgspec.Struct) -> bytes:
    """msgpack bytes of a message, decoded back through its Struct first (limits checked)."""
    data = ENCODER.encode(msg)
    DECODERS[type(msg)].decode(data)
    return data


# --- the plant ------------------------------------------------------------------------------
class FirstOrderPlant:
    """Each tuned DOF a first-order lag, y' = (gain·u − y) / tau, with noise.

    Replace this class to drive a robot: `tick(u)` applies the command for one control period
    and returns the measurement at its end; `pose` is where the robot is (for the recording).
    """

    # Per body velocity (schemas/plant.py's order): time constant s, steady-state m/s or rad/s
    # per unit of command.
    LAGS: ClassVar[dict[str, tuple[float, float]]] = {
        "v_x": (0.6, 1.0), "v_y": (0.6, 1.0), "v_z": (0.5, 1.0),
        "w_x": (0.4, 1.5), "w_y": (0.4, 1.5), "w_z": (0.4, 1.5)}

    def __init__(self, dofs: tuple[str, ...], dt_s: float, noise: np.ndarray,
                 rng: np.random.Generator):
        self.dofs, self.dt_s, self.noise, self.rng = dofs, dt_s, noise, rng
        self.tau_s = np.array([self.LAGS[d][0] for d in dofs])
        self.gain = np.array([self.LAGS[d][1] for d in dofs])
        self.decay = np.exp(-dt_s / self.tau_s)  # exact discretisation of the lag
        self.y = np.zeros(len(dofs))
        self.pose = np.zeros(4)  # x, y, z, yaw

    def tick(self, u: np.ndarray) -> np.ndarray:
        self.y = self.decay * self.y + (1.0 - self.decay) * self.gain * u
        v = {d: float(self.y[i]) for i, d in enumerate(self.dofs)}  # an untuned DOF stays 0
        x, y, z, yaw = self.pose
        yaw += v.get("w_z", 0.0) * self.dt_s
        fwd, side = v.get("v_x", 0.0), v.get("v_y", 0.0)
        self.pose = np.array([x + (fwd * math.cos(yaw) - side * math.sin(yaw)) * self.dt_s,
                              y + (fwd * math.sin(yaw) + side * math.cos(yaw)) * self.dt_s,
                              z + v.get("v_z", 0.0) * self.dt_s, yaw])
        return np.asarray(self.y + self.noise * self.rng.standard_normal(len(self.dofs)),
                          dtype=float)


def tuned_dofs(sc: dict[str, Any]) -> tuple[str, ...]:
    """The scenario's `plant.dofs` (absent: v_x and w_z), checked: a subset of the body
    velocities in their order, so that vector i of every message is DOF i."""
    dofs = tuple(sc["plant"].get("dofs", DEFAULT_DOFS))
    order = list(FirstOrderPlant.LAGS)
    if not dofs or any(d not in order for d in dofs) or \
            [order.index(d) for d in dofs] != sorted({order.index(d) for d in dofs}):
        raise SystemExit(f"first_order_plant: plant.dofs = {list(dofs)} in the scenario: "
                         f"expected a subset of {order} in that order")
    return dofs


class PiLoop:
    """The scenario's low-level loop: error → velocity-form PI (clamped) → plant → filter."""

    def __init__(self, sc: dict[str, Any], seed: int, index: int):
        t = sc["timing"]
        self.dofs = tuned_dofs(sc)
        n = len(self.dofs)
        self.dt_s, self.alpha = float(t["control_dt_s"]), float(t["filter_alpha"])
        self.u_max = np.asarray(t["u_max"], float)
        if self.u_max.shape != (n,):
            raise SystemExit(f"first_order_plant: timing.u_max has {self.u_max.size} values, "
                             f"plant.dofs {n}")
        self.per_dof = 2 if sc["agent"]["gain_form"] == "pi" else 3
        # gain_param "ti": a DOF's second gain is the integral time Ti, the authors' PI
        self.ti = sc["agent"].get("gain_param", "ki") == "ti"
        segs = sc["setpoint"]["schedule"] or [dict(sc["setpoint"], t_s=0.0)]
        self.seg_t = [float(s["t_s"]) for s in segs]
        # A set point the scenario leaves out (a DOF added later than v_x/w_z) is 0.
        self.seg_ref = [np.array([s.get(d, 0.0) for d in self.dofs], float) for s in segs]
        p = sc["plant"]
        noise = np.array([p["noise_v_mps"] if d[0] == "v" else p["noise_w_radps"]
                          for d in self.dofs])
        self.plant = FirstOrderPlant(self.dofs, self.dt_s, noise,
                                     np.random.default_rng([seed, index]))
        self.gains = np.zeros(n * self.per_dof)
        self.u, self.e1, self.e2, self.y = (np.zeros(n) for _ in range(4))
        self.tick_no = 0

    def ref_at(self, t_s: float) -> np.ndarray:
        return self.seg_ref[max(j for j, t0 in enumerate(self.seg_t) if t0 <= t_s + 1e-9)]

    def tick(self) -> dict[str, np.ndarray]:
        """One control tick; the row a PlantState reports."""
        ref = self.ref_at(self.tick_no * self.dt_s)
        e = ref - self.y
        n = len(self.dofs)
        g = self.gains.reshape(n, self.per_dof)
        kd = g[:, 2] if self.per_dof == 3 else np.zeros(n)
        if self.ti:  # du = Kp*(e_k - e_{k-1}) + (Kp*T/Ti)*e_{k-1}; before any gains, nothing
            ki = np.divide(g[:, 0], g[:, 1], out=np.zeros(n), where=g[:, 1] > 0)
            k1, k2, k3 = g[:, 0], -g[:, 0] + ki * self.dt_s, np.zeros(n)
        else:
            k1, k2, k3 = g[:, 0] + g[:, 1] * self.dt_s + kd / self.dt_s, -g[:, 0] - 2 * kd / \
                self.dt_s, kd / self.dt_s
        u = np.clip(self.u + k1 * e + k2 * self.e1 + k3 * self.e2, -self.u_max, self.u_max)
        self.e2, self.e1, self.u = self.e1, e, u
        y_raw = self.plant.tick(u)
        self.y = (1 - self.alpha) * self.y + self.alpha * y_raw
        self.tick_no += 1
        return {"ref": ref, "y_raw": y_raw, "y_filt": self.y.copy(), "u": u,
                "pose": self.plant.pose.copy(), "gains": self.gains.copy()}

    def vet(self, gains: tuple[float, ...], gain_max: float) -> str:
        """"" if the gains may reach the actuators, else the reason they are refused."""
        if len(gains) != len(self.gains):
            return "gains_wrong_length"
        if not all(0.0 <= g <= gain_max for g in gains):
            return "gains_out_of_range"
        if self.ti and not all(g > 0.0 for g in gains[1::2]):
            return "gains_out_of_range"  # a Ti of 0 is no PI
        return ""


# --- the run folder and the session ---------------------------------------------------------
def read_run_dir(run_dir: Path, plant_id: str, wait_s: float, run: str | None = None,
                 connect: str | None = None, credentials: Path | None = None) -> dict[str, Any]:
    """Where and who to connect as: run id, hub, user/password, TLS CA, mode, scenario.

    The run id and the hub come from pids.json, which `dqpid run` writes once it listens; a
    run whose services someone else started (`dqpid run --external`, docker compose), or a
    run on another machine, has none here: give `run` (and `connect` where no credentials
    name the hub) then. A scenario with a router is joined through it. The credentials are
    `credentials` if given, else the run folder's file of this plant's role only
    (credentials-<plant>.json, the one to copy to another machine) or its credentials.json.
    """
    deadline = time.monotonic() + wait_s
    pids: dict[str, Any] = {}
    state = ""  # of the run pids.json describes: an earlier one's, until a new run starts
    while not pids:
        if run is not None and (run_dir / "scenario.toml").exists():
            pids = {"run_id": run, "hub": connect}
            break
        try:
            record = json.loads((run_dir / "pids.json").read_text(encoding="utf-8"))
            state = str(record.get("state", ""))
            pids = record if state in ("starting", "running") else {}
        except (OSError, json.JSONDecodeError):
            pass
        if not pids and time.monotonic() > deadline:
            over = f" (its pids.json is of a run that is over: {state})" if state else ""
            raise SystemExit(f"first_order_plant: no run is starting in {run_dir}{over} after "
                             f"{wait_s:g} s (start `dqpid run ... --out {run_dir}` first; "
                             "for a run on another machine give --run ID)")
        time.sleep(0 if pids else 0.1)
    text = (run_dir / "scenario.toml").read_bytes()
    scenario = tomllib.loads(text.decode("utf-8"))
    router = scenario["services"].get("router", "")
    bus = {"run": pids["run_id"], "hub": connect or router or pids["hub"],
           "mode": "client" if router else "peer", "user": None, "password": None, "ca": None,
           "scenario": scenario, "sha256": hashlib.sha256(text).hexdigest()}
    creds_path = credentials if credentials is not None else credentials_in(run_dir, plant_id)
    if creds_path is not None:
        bus.update(read_credentials(creds_path, plant_id, connect))
    if not bus["hub"]:
        raise SystemExit("first_order_plant: --run needs --connect ENDPOINT (where the run is)")
    return bus


def credentials_in(run_dir: Path, plant_id: str) -> Path | None:
    """The run folder's credentials for `plant_id`: its own role's file if there is one."""
    for name in (f"credentials-{plant_id}.json", "credentials.json"):
        if (run_dir / name).exists():
            return run_dir / name
    return None


def read_credentials(path: Path, plant_id: str, connect: str | None) -> dict[str, Any]:
    """The hub, `plant_id`'s user and password and the TLS CA of a run's credentials file
    (credentials.json, or credentials-<plant>.json with that role only)."""
    try:
        creds = json.loads(path.read_text(encoding="utf-8"))
        roles, hub = creds["roles"], creds["hub"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"first_order_plant: cannot read the credentials {path}: "
                         f"{type(exc).__name__}: {exc}") from None
    role = roles.get(plant_id)
    if role is None:
        raise SystemExit(f"first_order_plant: {path} has no role {plant_id!r} (it has "
                         f"{', '.join(sorted(roles))})")
    ca = (creds.get("tls") or {}).get("root_ca_certificate")  # relative to the file
    return {"hub": connect or hub, "user": role["user"], "password": role["password"],
            "ca": None if ca is None else str(path.parent / ca)}


@contextmanager
def open_session(bus: dict[str, Any]) -> Iterator[zenoh.Session]:
    """The session to the run's hub, closed on every way out (an unclosed session hangs the
    interpreter at exit); SystemExit with one line if it cannot be opened."""
    opened = False
    try:
        with zenoh.open(zenoh_config(bus)) as session:
            opened = True
            yield session
    except zenoh.ZError as exc:
        if opened:  # a failure while it ran is not one of connecting
            raise
        why = re.sub(r"\s+at \S+\.rs:\d+\.?$", "", " ".join(str(exc).split()))
        tls = (", or a CA that did not sign the hub's certificate (take the run's tls/ca.pem)"
               if bus["hub"].startswith("tls/") else "")
        raise SystemExit(f"first_order_plant: cannot connect to {bus['hub']} ({why}); likely: "
                         "no router listening there, credentials of an earlier run (every run "
                         f"makes new ones){tls}") from None


def zenoh_config(bus: dict[str, Any]) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(bus["mode"]))
    cfg.insert_json5("connect/endpoints", json.dumps([bus["hub"]]))
    cfg.insert_json5("listen/endpoints", "[]")  # it connects out: no port to open on a robot
    cfg.insert_json5("scouting/multicast/enabled", "false")
    # Fail to open, rather than retry unheard, when the hub is not there within 10 s.
    cfg.insert_json5("connect/timeout_ms", "10000")
    cfg.insert_json5("connect/exit_on_failure", "true")
    if bus["user"]:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(bus["user"]))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(bus["password"]))
    if bus["ca"]:
        cfg.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(bus["ca"]))
    return cfg


# --- the protocol ---------------------------------------------------------------------------
class PlantNode:
    """One plant on the bus: the lockstep and realtime sequences of docs/plant-protocol.md."""

    def __init__(self, session: zenoh.Session, bus: dict[str, Any], plant_id: str,
                 agent_id: str, index: int, stop: threading.Event, caught: list[int]):
        self.session, self.run, self.id, self.agent_id = session, bus["run"], plant_id, agent_id
        self.sc, self.sha256, self.stop = bus["scenario"], bus["sha256"], stop
        self.caught = caught  # the signals that stopped it (main's handler appends)
        self.loop = PiLoop(self.sc, int(self.sc["seed"]), index)
        self.ticks_per_step = int(self.sc["timing"]["ticks_per_step"])
        self.inbox: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self.rejects: dict[str, int] = {}
        self.counters = {"steps": 0, "ticks": 0, "republished": 0, "gaps": 0}
        self.started = False
        self.stop_detail: str | None = None  # the run's stop: "" completed, else why it failed
        self.last: bytes | None = None  # the newest StepResult, sent again to a lost agent
        self.beats, self.next_beat = 0, 0.0
        base = f"dqpid/{self.run}/"
        msgpack = zenoh.Encoding("application/msgpack")
        self.pubs = {name: session.declare_publisher(  # BLOCK: DROP lost a fast stream's puts
            base + key, encoding=msgpack, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE) for name, key in (
            ("state", f"plant/{plant_id}/state"), ("step", f"plant/{plant_id}/step"),
            ("lifecycle", f"lifecycle/plant/{plant_id}"))}
        self.pubs["heartbeat"] = session.declare_publisher(
            base + f"heartbeat/plant/{plant_id}", congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.BEST_EFFORT, encoding=msgpack)
        self.token = session.liveliness().declare_token(base + f"alive/plant/{plant_id}")
        # Callbacks only hand the bytes over: the loop decodes, validates and counts.
        self.subs = [session.declare_subscriber(base + key, self._enqueue(name))
                     for name, key in (("control", "control"),
                                       ("gains", f"agent/{agent_id}/gains"))]

    def _enqueue(self, name: str) -> Any:
        def on_sample(sample: zenoh.Sample) -> None:
            self.inbox.put((name, sample.payload.to_bytes()))
        return on_sample

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        for pub in self.pubs.values():
            pub.undeclare()
        self.token.undeclare()

    def reject(self, reason: str) -> None:
        self.rejects[reason] = self.rejects.get(reason, 0) + 1

    def lifecycle(self, state: State, detail: str = "") -> None:
        self.pubs["lifecycle"].put(encode(Lifecycle(
            service="plant", id=self.id, state=state, detail=detail, wall_t_ns=time.time_ns(),
            scenario_sha256=self.sha256 if state == "ready" else "",
            version="first_order_plant 1" if state == "ready" else "")))

    def beat(self) -> None:
        if time.monotonic() >= self.next_beat:
            self.next_beat, self.beats = time.monotonic() + 1.0, self.beats + 1
            self.pubs["heartbeat"].put(encode(Heartbeat(
                service="plant", id=self.id, seq=self.beats, wall_t_ns=time.time_ns(),
                pid=os.getpid())))

    def take(self, wait_s: float) -> tuple[GainCommand | None, bool]:
        """The next valid message (None: nothing in time) and whether the run goes on."""
        try:
            name, data = self.inbox.get(timeout=max(wait_s, 0.0))
        except queue.Empty:
            return None, True
        try:
            msg = (CONTROL_DECODER if name == "control" else GAINS_DECODER).decode(data)
        except msgspec.ValidationError:
            self.reject("invalid")
            return None, True
        except msgspec.DecodeError:
            self.reject("malformed")
            return None, True
        if isinstance(msg, RunControl):
            if msg.run_id != self.run:
                self.reject("wrong_run")
                return None, True
            if msg.action == "stop":
                self.stop_detail = msg.detail
                return None, False
            if self.started:
                self.reject("already_started")
                return None, True
            self.start()
            return None, True
        if msg.plant_id != self.id or msg.agent_id != self.agent_id or not self.started:
            self.reject("not_addressed")
            return None, True
        return msg, True

    def start(self) -> None:
        self.started = True
        self.lifecycle("running", f"started ({self.sc['mode']})")
        self.wait_matched(self.pubs["step"])  # the agent's subscription, normally at once
        y, ref = self.loop.y.copy(), self.loop.ref_at(0.0)
        self.publish_step(StepResult(plant_id=self.id, step=0, t_ns=0, y=floats(y),
                                     ref=floats(ref), ref_step=floats(ref),
                                     e_start=floats(ref - y), wall_t_ns=time.time_ns()))

    def publish_step(self, result: StepResult) -> None:
        self.last = encode(result)
        self.pubs["step"].put(self.last)

    def run_ticks(self, n: int) -> list[dict[str, np.ndarray]]:
        rows = [self.loop.tick() for _ in range(n)]
        self.counters["ticks"] += n
        return rows

    def publish_rows(self, rows: list[dict[str, np.ndarray]], first_tick: int,
                     e_start: np.ndarray) -> None:
        """StepResult of the step just run (what the learner waits for), then its ticks."""
        self.counters["steps"] += 1
        dt = self.loop.dt_s
        t_ns = round(self.loop.tick_no * dt * 1e9)
        self.publish_step(StepResult(
            plant_id=self.id, step=self.counters["steps"], t_ns=t_ns, y=floats(rows[-1]["y_filt"]),
            ref=floats(self.loop.ref_at(self.loop.tick_no * dt)), ref_step=floats(rows[0]["ref"]),
            e_start=floats(e_start), e_ticks=tuple(floats(r["ref"] - r["y_filt"]) for r in rows),
            wall_t_ns=time.time_ns()))
        now = time.time_ns()
        for j, r in enumerate(rows):
            x, y, z, yaw = (float(v) for v in r["pose"])
            self.pubs["state"].put(encode(PlantState(
                plant_id=self.id, tick=first_tick + j, t_ns=round((first_tick + j + 1) * dt * 1e9),
                wall_t_ns=now, ref=floats(r["ref"]), y_raw=floats(r["y_raw"]),
                y_filt=floats(r["y_filt"]), u=floats(r["u"]), x_m=x, y_m=y, z_m=z, yaw_rad=yaw,
                gains=floats(r["gains"]), roll_rad=0.0, pitch_rad=0.0)))

    def step(self, n: int) -> None:
        """Run a learning step of n ticks and publish it."""
        first, ref = self.loop.tick_no, self.loop.ref_at(self.loop.tick_no * self.loop.dt_s)
        e_start = ref - self.loop.y
        self.publish_rows(self.run_ticks(n), first, e_start)

    def apply(self, cmd: GainCommand) -> bool:
        reason = self.loop.vet(cmd.gains, float(self.sc["agent"]["gain_max"]))
        if reason:
            self.reject(reason)  # the gains in force stay
            return False
        self.loop.gains = np.asarray(cmd.gains, float)
        return True

    def exit_code(self) -> int:
        """0 only for a run that completed (its stop gives no reason); 128 + N stopped here by
        signal N; 1 for a run that failed or was stopped."""
        if self.stop_detail is None and self.caught:
            return 128 + self.caught[0]
        return 0 if self.stop_detail == "" else 1

    def outcome(self) -> str:
        """Why it stopped, in words (the run's own reason where it gave one)."""
        if self.stop_detail is None and self.caught:
            return f"stopped by {signal.Signals(self.caught[0]).name} before the run ended"
        if self.stop_detail is None:
            return "stopped before the run ended"
        return f"the run stopped: {self.stop_detail}" if self.stop_detail else \
            "the run completed"

    def wait_matched(self, pub: Any, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)

    def serve(self) -> int:
        self.lifecycle("starting")
        self.wait_matched(self.pubs["lifecycle"])  # the supervisor's subscription
        self.lifecycle("ready")
        realtime = self.sc["mode"] == "realtime"
        try:
            code = self.serve_realtime() if realtime else self.serve_lockstep()
        except Exception as exc:  # a bug: say so on the bus, then the traceback
            self.lifecycle("failed", f"{type(exc).__name__}: {exc}")
            raise
        self.lifecycle("stopped", json.dumps({"exit_code": code, "rejected": self.rejects,
                                              "counters": self.counters}, sort_keys=True))
        return code

    def serve_lockstep(self) -> int:
        steps = int(self.sc["steps"])
        while not self.stop.is_set():
            self.beat()
            cmd, going = self.take(0.05)
            if not going:
                return self.exit_code()
            if cmd is None:
                continue
            k = self.counters["steps"]
            if cmd.step != k or k >= steps:
                self.reject("duplicate_step" if cmd.step < k else "future_step"
                            if cmd.step > k else "beyond_steps")
                if self.last is not None:  # an agent out of step: tell it where we are
                    self.counters["republished"] += 1
                    self.pubs["step"].put(self.last)
                continue
            self.apply(cmd)
            self.step(self.ticks_per_step)
        return self.exit_code()

    def serve_realtime(self, timeout_steps: int = 3) -> int:
        t = self.sc["timing"]
        period_s = float(t["control_dt_s"]) / float(t["time_scale"])
        safe = self.sc.get("safe_gains") or ()
        rows: list[dict[str, np.ndarray]] = []
        next_tick, first, e_start = 0.0, 0, np.zeros(len(self.loop.dofs))
        newest, heard_at, in_gap = -1, 0, False
        while not self.stop.is_set():
            self.beat()
            wait = next_tick - time.monotonic() if self.started else 0.05
            cmd, going = self.take(min(wait, 0.05))
            if not going:
                return self.exit_code()
            if self.started and next_tick == 0.0:
                next_tick = time.monotonic() + period_s
            if cmd is not None and not newest < cmd.step <= self.counters["steps"]:
                self.reject("stale_step" if cmd.step <= newest else "future_step")
            elif cmd is not None and self.apply(cmd):
                newest, heard_at = cmd.step, self.counters["steps"]
                if in_gap:
                    in_gap = False
                    self.lifecycle("running", f"command gap ended at step {heard_at}")
            if not self.started or time.monotonic() < next_tick:
                continue
            next_tick = max(next_tick + period_s, time.monotonic())  # late: skip, never burst
            if not rows:
                first = self.loop.tick_no
                e_start = self.loop.ref_at(first * self.loop.dt_s) - self.loop.y
            rows += self.run_ticks(1)
            if len(rows) == self.ticks_per_step:
                self.publish_rows(rows, first, e_start)
                rows = []
                if not in_gap and self.counters["steps"] - heard_at >= timeout_steps:
                    in_gap = True
                    self.counters["gaps"] += 1
                    if safe:
                        self.loop.gains = np.asarray(safe, float)
                    self.lifecycle("running", f"command gap at step {self.counters['steps']}")
        return self.exit_code()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", type=Path, required=True, help="the `dqpid run --out` folder")
    p.add_argument("--index", type=int, default=0, help="plant I of the run (plant<I>/agent<I>)")
    p.add_argument("--schemas", type=Path,
                   default=Path(__file__).resolve().parent.parent / "docs" / "schemas",
                   help="the published JSON Schemas (docs/schemas of the DQPID checkout)")
    p.add_argument("--wait-s", type=float, default=60.0, help="how long to wait for the run")
    p.add_argument("--run", default=None, metavar="ID",
                   help="the run id, for a run without pids.json (`dqpid run --external`)")
    p.add_argument("--connect", default=None, metavar="ENDPOINT",
                   help="where to connect instead of the run folder's hub, e.g. "
                        "tcp/10.0.0.1:7447")
    p.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                   help="the run's credentials for this plant (default: the run folder's "
                        "credentials-plant<I>.json, else its credentials.json)")
    args = p.parse_args(argv)
    check_schemas(args.schemas)
    plant_id, agent_id = f"plant{args.index}", f"agent{args.index}"
    bus = read_run_dir(args.run_dir, plant_id, args.wait_s, args.run, args.connect,
                       args.credentials)
    stop, caught = threading.Event(), list[int]()

    def on_signal(signum: int, _frame: Any) -> None:
        caught.append(signum)
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    print(f"first_order_plant: {plant_id} joins run {bus['run']} at {bus['hub']} "
          f"({bus['scenario']['mode']})", flush=True)
    with open_session(bus) as session:
        node = PlantNode(session, bus, plant_id, agent_id, args.index, stop, caught)
        try:
            code = node.serve()
        finally:
            node.close()
    print(f"first_order_plant: {node.counters['steps']} steps, {node.counters['ticks']} ticks, "
          f"rejected {sum(node.rejects.values())} {node.rejects}; {node.outcome()}", flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
