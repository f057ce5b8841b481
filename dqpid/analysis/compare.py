"""Run several learner variants and baselines on the same scenario and seeds, side by side.

A variant is a preset plus agent-field overrides, or a fixed-gain baseline. Runs are in-process
(`dqpid.inprocess`), spread over the machine's cores in spawned worker processes, or run as
tasks on a Dask cluster (`dask=`, see dqpid.analysis.cluster). The table reports mean ± std
over seeds and, per DOF, the ratio of seed means of whole-run IAE against the fixed random
initial gains and against the tuned fixed PI, on the filtered and raw signal.

A run travels as plain values, the complete scenario as TOML text and the baseline's name, and
comes back as its summary in msgspec JSON bytes, wherever it runs: no object of ours is
pickled on the way to a worker or back, and a local and a cluster sweep of the same seeds
give equal summaries (the wall time of each run aside).
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from dqpid.errors import ConfigError
from dqpid.schemas.plant import EXTERNAL
from dqpid.schemas.scenario import Scenario, scenario_from_dict, scenario_to_toml

if TYPE_CHECKING:
    from dqpid.inprocess import InprocessResult


@dataclass(frozen=True)
class Variant:
    """One thing to compare: a learner preset with overrides, or a fixed-gain baseline."""

    name: str
    preset: str = "recommended"
    agent: dict[str, Any] = field(default_factory=dict)
    baseline: str | None = None
    about: str = ""


STANDARD_VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("recommended", about="our preset"),
        Variant("recommended-autotune", agent={"initial_gains": "autotune"},
                about="our preset, started from the run's relay autotune"),
        Variant("recommended-no-harm", agent={"initial_gains": "autotune", "no_harm": True},
                about="our preset from the relay autotune, with the no-harm guard"),
        Variant("original", preset="original", about="the paper's DQPID (cross_max, as coded)"),
        Variant("iq-pid", preset="original", agent={"rule": "single"}, about="IQ-PID (single Q)"),
        Variant("original-authors", preset="original",
                agent={"gain_param": "ti", "grid_floor": "shrink", "initial_floor": 0.31},
                about="original with the authors' (Kp, Ti) PI, step shrinking, max(2U, 0.31)"),
        Variant("fixed-initial", baseline="fixed-initial", about="the random initial gains, fixed"),
        Variant("fixed-tuned", baseline="fixed-tuned", about="grid-searched fixed PI"),
        Variant("fixed-autotune", baseline="fixed-autotune", about="relay autotune + ZN PI"),
        Variant("adaptive", baseline="adaptive",
                about="relay start, then RLS model + SIMC PI retuned online"),
    )
}

def _rec(name: str, about: str, **agent: Any) -> Variant:
    return Variant(name, preset="recommended", agent=agent, about=about)


# Option sets around the recommended preset, measured to choose it (docs/results.md).
SWEEP_VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        _rec("rec-no-gate", "recommended without the learning gate", learn_gate=False),
        _rec("rec-no-recentre", "recommended without recentring", recentre=False),
        _rec("rec-additive", "additive grid, K 0.3", grid="additive", k_step=0.3),
        _rec("rec-additive-05", "additive grid, K 0.5", grid="additive", k_step=0.5),
        _rec("rec-multiplicative", "multiplicative grid x2 (K 1.0)", grid="multiplicative",
             k_step=1.0),
        _rec("rec-hybrid-03", "hybrid grid, K 0.3", k_step=0.3),
        _rec("rec-joint", "one joint learner (81 actions)", factoring="joint"),
        _rec("rec-centroids", "state centroids instead of one state", state_space="centroids"),
        _rec("rec-gamma095", "gamma 0.95", gamma=0.95),
        _rec("rec-n8", "invariance N 8", n_invariance=8),
        _rec("rec-iae", "iae reward", reward="iae"),
        _rec("rec-optimistic", "optimistic Q init", q_init="optimistic"),
        _rec("rec-cross-max", "cross_max update", rule="cross_max"),
        _rec("rec-single", "single Q table (IQ-PID rule)", rule="single"),
        _rec("rec-no-osc-guard", "without the oscillation guard", osc_guard=False),
        _rec("rec-osc-ki-only", "guard lowers ki only (kp kept)", osc_kp_up=False),
        _rec("rec-osc-no-hold", "guard without holding the damped centre", osc_hold=0),
        _rec("rec-osc-amp2", "guard threshold 2 bands (instead of 6)", osc_amp=2.0),
    )
}

ALL_VARIANTS = {**STANDARD_VARIANTS, **SWEEP_VARIANTS}


def parse_variant(spec: str) -> Variant:
    """A known variant name, or `base+key=value+key=value` (agent overrides, TOML values).

    Example: `recommended+grid=additive+k_step=0.5`.
    """
    base_name, *assignments = spec.split("+")
    base = ALL_VARIANTS.get(base_name)
    if base is None or (base.baseline is not None and assignments):
        raise ConfigError(f"unknown variant {base_name!r}; known: {sorted(ALL_VARIANTS)}")
    agent = dict(base.agent)
    for item in assignments:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"variant {spec!r}: expected key=value, got {item!r}")
        try:
            agent[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            agent[key] = value  # a bare word such as additive
    return Variant(spec, preset=base.preset, agent=agent, baseline=base.baseline, about=base.about)


def resolve_variants(names: Sequence[str]) -> list[Variant]:
    """Variants by name or `base+key=value` spec; ConfigError naming an unknown one."""
    return [parse_variant(n) for n in names]


METRIC_KEYS = ("iae", "rmse", "rmse_final", "settling_time_s", "overshoot")


def scenario_for(base: Scenario, variant: Variant, seed: int, steps: int | None) -> Scenario:
    raw = msgspec.to_builtins(base)
    raw["preset"] = variant.preset
    raw["agent"] = dict(variant.agent)
    raw["seed"] = seed
    if steps is not None:
        raw["steps"] = steps
    return scenario_from_dict(raw, f"<{base.name}:{variant.name}>")


Job = Callable[[str, str | None], bytes]  # (scenario TOML, baseline) -> summary JSON bytes


def run_job(scenario_toml: str, baseline: str | None) -> bytes:
    """One run of a sweep, where a worker runs it: the summary of the scenario given as TOML
    (with that baseline, or learning), as msgspec JSON bytes."""
    return encode_summary(run_toml(scenario_toml, baseline)[1].summary)


def run_toml(scenario_toml: str, baseline: str | None) -> tuple[Scenario, InprocessResult]:
    """The scenario given as TOML and its in-process run (with that baseline, or learning)."""
    from dqpid.inprocess import run_inprocess

    scenario = scenario_from_dict(tomllib.loads(scenario_toml), "<sweep job>")
    return scenario, run_inprocess(scenario, baseline=baseline)  # type: ignore[arg-type]


def encode_summary(summary: dict[str, Any]) -> bytes:
    return msgspec.json.encode(summary, enc_hook=_plain)


def _plain(obj: Any) -> Any:
    """A numpy value in a summary as the Python value it holds."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def check_simulated(base: Scenario) -> None:
    """compare runs the scenario's simulator: a plant of one's own has none (ConfigError)."""
    if base.plant.kind == EXTERNAL:
        raise ConfigError(f"{base.name}: $.plant.kind: compare runs simulated plants; an "
                          "'external' plant joins a `dqpid run` (docs/plant-protocol.md)")


def run_compare(
    base: Scenario,
    variants: Sequence[Variant],
    seeds: Iterable[int],
    steps: int | None = None,
    workers: int | None = None,
    dask: str | None = None,
    job: Job = run_job,
) -> dict[str, list[dict[str, Any]]]:
    """Summaries per variant name, one per seed, in seed order. `dask`: the address of a Dask
    scheduler to run them on ("local": a LocalCluster of `workers` processes); else a pool of
    `workers` local processes (default: one per core). `job`: what runs one (a module-level
    function, so that a worker can import it), by default `run_job`."""
    check_simulated(base)
    seeds = list(seeds)
    tomls = [scenario_to_toml(scenario_for(base, v, s, steps)) for v in variants for s in seeds]
    baselines = [v.baseline for v in variants for _ in seeds]
    if dask is not None:
        from dqpid.analysis.cluster import run_on_dask

        encoded = run_on_dask(dask, job, tomls, baselines, workers=workers)
    elif (workers or os.cpu_count() or 1) == 1:
        encoded = [job(t, b) for t, b in zip(tomls, baselines, strict=True)]
    else:
        with ProcessPoolExecutor(workers or os.cpu_count(),
                                 mp_context=get_context("spawn")) as pool:
            encoded = list(pool.map(job, tomls, baselines))
    results = [msgspec.json.decode(e) for e in encoded]
    out: dict[str, list[dict[str, Any]]] = {}
    for i, v in enumerate(variants):
        out[v.name] = results[i * len(seeds) : (i + 1) * len(seeds)]
    return out


def _values(summaries: list[dict[str, Any]], signal: str, key: str, dof: str) -> np.ndarray:
    """One value per run; a metric a run does not define (None: overshoot of a DOF whose set
    point never stepped) is left out."""
    return np.array([v for s in summaries if (v := s[signal][key][dof]) is not None], dtype=float)


def aggregate(results: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Mean/std per variant, metric, signal and DOF, plus IAE ratios of seed means."""
    agg: dict[str, Any] = {}
    ref_init = results.get("fixed-initial")
    ref_tuned = results.get("fixed-tuned")
    for name, runs in results.items():
        entry: dict[str, Any] = {"seeds": [r["seed"] for r in runs]}
        dofs = list(runs[0]["metrics"]["iae"]) if runs else []  # the scenario's tuned DOFs
        for signal in ("metrics", "metrics_raw"):
            block: dict[str, Any] = {}
            for key in METRIC_KEYS:
                for dof in dofs:
                    vals = _values(runs, signal, key, dof)
                    block[f"{key}.{dof}"] = ({"mean": float(vals.mean()), "std": float(vals.std())}
                                             if len(vals) else {"mean": None, "std": None})
            for label, ref in (("vs_initial", ref_init), ("vs_tuned", ref_tuned)):
                if ref is None:
                    continue
                for dof in dofs:
                    num = _values(runs, signal, "iae", dof).mean()
                    den = _values(ref, signal, "iae", dof).mean()
                    block[f"iae_ratio_{label}.{dof}"] = float(num / den) if den > 0 else None
            entry[signal] = block
        agg[name] = entry
    return agg


def markdown_table(agg: dict[str, Any], signal: str = "metrics") -> str:
    """One row per variant: IAE and RMSE mean ± std per DOF, and IAE ratios."""
    first: dict[str, Any] = next(iter(agg.values()))[signal] if agg else {}
    dofs = [k.removeprefix("iae.") for k in first if k.startswith("iae.")] or ["v_x", "w_z"]
    # Short names where the first letters tell the DOFs apart (v / w), else the full ones.
    short = " / ".join(d[0] if len({x[0] for x in dofs}) == len(dofs) else d for d in dofs)
    head = (
        "| variant | " + " | ".join(f"IAE {d}" for d in dofs) + " | "
        + " | ".join(f"RMSE {d}" for d in dofs) + f" | settling {short} [s] "
        f"| IAE / fixed-initial ({short}) | IAE / fixed-tuned ({short}) |"
    )
    lines = [head, "|" + "---|" * (4 + 2 * len(dofs))]
    for name, entry in agg.items():
        b = entry[signal]

        def ms(key: str, b: dict[str, Any] = b) -> str:
            return f"{b[key]['mean']:.3f} ± {b[key]['std']:.3f}"

        def ratio(label: str, b: dict[str, Any] = b) -> str:
            vals = [b.get(f"iae_ratio_{label}.{d}") for d in dofs]
            return "–" if any(v is None for v in vals) else " / ".join(f"{v:.2f}" for v in vals)

        settle = " / ".join("–" if (s := b[f"settling_time_s.{d}"]["mean"]) is None else f"{s:.1f}"
                            for d in dofs)
        lines.append(
            f"| {name} | " + " | ".join(ms(f"iae.{d}") for d in dofs) + " | "
            + " | ".join(ms(f"rmse.{d}") for d in dofs)
            + f" | {settle} | {ratio('vs_initial')} | {ratio('vs_tuned')} |"
        )
    return "\n".join(lines)


def table_notes(agg: dict[str, Any]) -> list[str]:
    """What the table's units are and why a ratio column is empty: said under it on the
    console (the table heads stay short)."""
    notes = ["IAE in m (v_*) or rad (w_*), RMSE in m/s or rad/s; ratios: the variant's mean IAE "
             "over the reference's"]
    for ref in ("fixed-initial", "fixed-tuned"):
        if ref not in agg:
            notes.append(f"IAE / {ref} –: {ref} is not among the variants (add it to "
                         f"--variants for that ratio)")
    return notes
