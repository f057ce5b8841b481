"""Fixed-gain baselines: a grid search of PI(D) gains, and a relay (Åström–Hägglund) autotune.

Both work on the nominal plant of a scenario: no measurement noise, no plant changes, the
scenario's first set point held constant, starting from rest, and both tune the loop the PID
really closes (plant plus measurement filter, error from the filtered signal). The grid search
can instead tune a changed plant (`changes`: applied from t = 0, everything else as above): what
an oracle that knew the change would pick, the reference an adapting tuner is judged against.

`grid_search_gains` runs one short episode per candidate gain set, applying the candidate to
both DOFs at once and scoring each DOF by its own IAE of the filtered signal (the DOFs are only
weakly coupled), so the cost is one run per candidate, not per pair. A multiplicative
refinement around each DOF's best follows. About 40 runs of 20 s: a few seconds per scenario.

`relay_autotune` replaces the PID by a relay u = bias ± h on the filtered error, per DOF at the
same time, with the bias re-centred every period so that the oscillation is symmetric. The
ultimate gain is Ku = 4h/(π·a) (describing function; a = half peak-to-peak of the filtered
signal), the ultimate period Pu the mean time between upward switches over the last periods,
and the gains follow Ziegler–Nichols: PI kp = 0.45·Ku, ki = 0.54·Ku/Pu; PID kp = 0.6·Ku,
ki = 1.2·Ku/Pu, kd = 0.075·Ku·Pu. ZN aims at quarter-amplitude decay: an aggressive reference
point, not an optimum.

`cached_gains` memoises either result on disk under a key that covers everything the gains
depend on (`tuning_cache_key`), so a baseline costs its few seconds once per scenario.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import itertools
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import msgspec
import numpy as np
from numpy.typing import NDArray

from dqpid.core.pid import MeasurementFilter
from dqpid.errors import PlantError
from dqpid.plants.loop import ControlLoop
from dqpid.plants.mjcf import model_path
from dqpid.plants.relay import Relay, RelayResult, ziegler_nichols
from dqpid.schemas.plant import PlantChange
from dqpid.schemas.scenario import Scenario, SetPoint, scenario_builtins

Array = NDArray[np.float64]

DEFAULT_KP = (0.5, 1.0, 2.0, 4.0)
DEFAULT_KI = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
REFINE_FACTORS = (0.7, 1.0, 1.4)


def nominal_scenario(scenario: Scenario, changes: Sequence[PlantChange] = ()) -> Scenario:
    """The scenario without noise, at its first set point held constant, and without plant
    changes but `changes`, which apply from t = 0 (in their order: a later one of a kind wins).
    Its loop takes parallel (kp, ki[, kd]) gains whatever agent.gain_param says: the tuners
    here give those."""
    first = scenario.setpoint.segments()[0]
    from_start = tuple(msgspec.structs.replace(c, t_s=0.0) for c in changes)
    plant = msgspec.structs.replace(scenario.plant, noise_v_mps=0.0, noise_w_radps=0.0,
                                    changes=from_start)
    held = {k: v for k, v in msgspec.structs.asdict(first).items() if k != "t_s"}
    agent = msgspec.structs.replace(scenario.agent, gain_param="ki")
    return msgspec.structs.replace(scenario, plant=plant, agent=agent,
                                   setpoint=SetPoint(**held))


def fixed_gain_iae(loop: ControlLoop, gains: Sequence[float], duration_s: float) -> Array:
    """Per-DOF IAE of the filtered signal over a run from rest with these gains held.

    An unstable simulation scores +inf instead of raising (a candidate that breaks the plant
    is simply a bad candidate).
    """
    loop.reset(seed=0)
    steps = max(1, math.ceil(duration_s / loop.scenario.step_s - 1e-9))
    total = np.zeros(loop.n_dof)
    try:
        for i in range(steps):
            result = loop.step(gains if i == 0 else None)
            total += np.abs(result.ref - result.y_filt).sum(axis=0) * loop.dt_s
    except PlantError:
        return np.full(loop.n_dof, np.inf)
    return total


@dataclass(frozen=True)
class TunedGains:
    gains: tuple[float, ...]  # flat, per DOF (kp, ki[, kd])
    iae: tuple[float, ...]  # per-DOF IAE of the chosen gains over the tuning run
    runs: int  # episodes simulated


def grid_search_gains(scenario: Scenario, *, kp_grid: Sequence[float] = DEFAULT_KP,
                      ki_grid: Sequence[float] = DEFAULT_KI, kd_grid: Sequence[float] = (0.0,),
                      duration_s: float = 20.0, refine: bool = True,
                      changes: Sequence[PlantChange] = ()) -> TunedGains:
    """Best fixed gains per DOF by IAE of the filtered signal on the nominal plant, or on the
    plant with `changes` applied from t = 0 (see `nominal_scenario`)."""
    loop = ControlLoop(nominal_scenario(scenario, changes), 0)
    pid = scenario.agent.gain_form == "pid"
    kd_values = kd_grid if pid else (0.0,)
    grid = [c if pid else c[:2] for c in itertools.product(kp_grid, ki_grid, kd_values)]
    best = _best_per_dof(loop, [[c] * loop.n_dof for c in grid], duration_s)
    runs = len(grid)
    if refine:
        pairs = [[_scaled(best[d], f, g) for d in range(loop.n_dof)]
                 for f, g in itertools.product(REFINE_FACTORS, REFINE_FACTORS)]
        best = _best_per_dof(loop, pairs, duration_s, start=best)
        runs += len(pairs)
    gains = tuple(float(v) for per in best for v in per)
    iae = fixed_gain_iae(loop, gains, duration_s)
    return TunedGains(gains=gains, iae=tuple(float(v) for v in iae), runs=runs + 1)


def _scaled(gains: tuple[float, ...], f_kp: float, f_ki: float) -> tuple[float, ...]:
    return (gains[0] * f_kp, gains[1] * f_ki, *gains[2:])


def _best_per_dof(loop: ControlLoop, candidates: list[list[tuple[float, ...]]], duration_s: float,
                  start: list[tuple[float, ...]] | None = None) -> list[tuple[float, ...]]:
    """For each DOF the candidate with the lowest IAE; candidates[j][d] is DOF d's gains."""
    best = list(start) if start else [candidates[0][d] for d in range(loop.n_dof)]
    best_iae = np.full(loop.n_dof, np.inf)
    for pair in candidates:
        iae = fixed_gain_iae(loop, [v for per in pair for v in per], duration_s)
        for d in range(loop.n_dof):
            if iae[d] < best_iae[d]:
                best_iae[d], best[d] = iae[d], pair[d]
    return best


def relay_oscillation(tick: Callable[[Array], Array], ref: Array, h: Array, *, u_max: Array,
                      alpha: float, dt_s: float, ticks: int, bias: Array | None = None,
                      y0: Array | None = None, periods: int = 3) -> tuple[Array, Array]:
    """(amplitude, period) per DOF of a relay loop on the filtered error, last `periods` cycles.

    tick: runs one control tick with a command, returns the (noisy) measurement. bias: starting
    relay centre (the steady command at the set point, if known); y0: starting filter value.
    The plant must already be near the set point for the relay to switch.
    """
    filt = MeasurementFilter(len(ref), alpha)
    filt.reset(y0)
    relay = Relay(ref, h, u_max=u_max, ticks=ticks, y=filt.y, bias=bias)
    while not relay.done:
        relay.measured(filt.update(tick(relay.command(filt.y))))
    return relay.oscillation(dt_s, periods)


def relay_autotune(scenario: Scenario, *, amplitude: Sequence[float] | None = None,
                   approach_gains: Sequence[float] = (1.0, 0.3), approach_s: float = 20.0,
                   duration_s: float = 60.0) -> RelayResult:
    """Relay experiment on the nominal plant → Ku, Pu → Ziegler–Nichols gains per DOF.

    A conservative PI (`approach_gains` (kp, ki) on every DOF) first brings the loop to the
    set point for `approach_s`; its last command is the relay's starting bias.
    amplitude: relay half-height h per DOF in command units (default 0.1 × u_max).
    """
    nominal = nominal_scenario(scenario)
    loop = ControlLoop(nominal, 0)
    loop.reset(seed=0)
    per_dof = list(approach_gains) + ([0.0] if scenario.agent.gain_form == "pid" else [])
    result = loop.step(per_dof * loop.n_dof)
    for _ in range(max(0, round(approach_s / nominal.step_s) - 1)):
        result = loop.step()
    u_max = np.asarray(nominal.timing.u_max, dtype=np.float64)
    h = 0.1 * u_max if amplitude is None else np.asarray(amplitude, dtype=np.float64)
    amp, pu = relay_oscillation(lambda u: loop.plant.tick(u)[1], loop.ref_at(loop.t_s), h,
                                u_max=u_max, alpha=nominal.timing.filter_alpha, dt_s=loop.dt_s,
                                ticks=round(duration_s / loop.dt_s), bias=result.u[-1],
                                y0=loop.filter.y)
    ku = 4.0 * h / (math.pi * amp)
    gains = tuple(g for d in range(loop.n_dof)
                  for g in ziegler_nichols(float(ku[d]), float(pu[d]), scenario.agent.gain_form))
    return RelayResult(ku=tuple(ku.tolist()), pu_s=tuple(pu.tolist()),
                       amplitude=tuple(amp.tolist()), gains=gains)


# --- cached baseline gains --------------------------------------------------------------------

TuningMethod = Literal["grid", "relay"]
_CACHE_VERSION = "tuning-v1"  # bump when the tuning procedures change


def tuning_cache_key(scenario: Scenario, method: TuningMethod) -> str:
    """Hash of everything the tuned gains depend on (not the seed, steps, schedule tail, name).

    Covers the method and its constants, the plant options and model file bytes, the MuJoCo
    version (4.0.1 and 4.2.0 gave gains apart in the 13th digit), the first set point, the
    timing and the gain form, so a stale cache entry can never be picked up.
    """
    nominal = nominal_scenario(scenario)
    parts = {
        "version": _CACHE_VERSION,
        "mujoco": importlib.metadata.version("mujoco"),
        "method": method,
        "grid": [DEFAULT_KP, DEFAULT_KI, REFINE_FACTORS],
        "plant": scenario_builtins(nominal)["plant"],
        "model_sha256": hashlib.sha256(
            model_path(nominal.plant.kind, nominal.plant.model_version).read_bytes()).hexdigest(),
        "setpoint": scenario_builtins(nominal)["setpoint"],
        "timing": msgspec.to_builtins(msgspec.structs.replace(nominal.timing, time_scale=1.0)),
        "gain_form": nominal.agent.gain_form,
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:20]


def compute_gains(scenario: Scenario, method: TuningMethod) -> Array:
    """Baseline gains by grid search ("grid") or relay autotune ("relay"), uncached."""
    if method == "grid":
        return np.asarray(grid_search_gains(scenario).gains, dtype=np.float64)
    if method == "relay":
        return np.asarray(relay_autotune(scenario).gains, dtype=np.float64)
    raise PlantError(f"unknown tuning method {method!r}; expected 'grid' or 'relay'")


def default_cache_dir() -> Path:
    """$DQPID_CACHE_DIR/tuning, else ~/.cache/dqpid/tuning."""
    root = os.environ.get("DQPID_CACHE_DIR")
    return (Path(root) if root else Path.home() / ".cache" / "dqpid") / "tuning"


def cached_gains(scenario: Scenario, method: TuningMethod, cache_dir: Path | None = None) -> Array:
    """`compute_gains`, memoised in one small JSON file per cache key.

    An unreadable or mismatching entry is recomputed and rewritten (write-then-rename, so a
    concurrent reader never sees half a file).
    """
    key = tuning_cache_key(scenario, method)
    path = (cache_dir or default_cache_dir()) / f"{method}-{key}.json"
    n_gains = scenario.n_dof * (3 if scenario.agent.gain_form == "pid" else 2)
    try:
        entry = json.loads(path.read_text(encoding="utf-8"))
        gains = np.asarray(entry["gains"], dtype=np.float64)
        if entry.get("key") == key and gains.shape == (n_gains,) and np.all(np.isfinite(gains)):
            return gains
    except (OSError, ValueError, KeyError, TypeError):
        pass
    gains = compute_gains(scenario, method)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    entry = {"key": key, "method": method, "scenario": scenario.name, "gains": gains.tolist()}
    tmp.write_text(json.dumps(entry, indent=1), encoding="utf-8")
    tmp.replace(path)
    return gains
