"""Every constant and option of the learner as one frozen msgspec Struct, and the two presets.

`original` reproduces the paper and the authors' code (with their bugs fixed). `recommended` is
the combination chosen by measurement (see docs/results.md for the sweep that chose it). A preset
is a complete `AgentParams`; a scenario may override single fields on top of it.
"""

from __future__ import annotations

import math
from typing import Literal

import msgspec

# The options' Literal types are defined here, once; the modules that act on them import them.
GainForm = Literal["pi", "pid"]
# ki: the second gain of a DOF is the integral gain ki (ours); ti: it is the integral time Ti,
# and the PI is the authors' Δu = Kp·(e_k − e_{k−1}) + (Kp·dt/Ti)·e_{k−1} (dqpid.core.pid).
GainParam = Literal["ki", "ti"]
# clip: grid values below 0 are clipped to 0 (ours); shrink: a child grid's step is multiplied
# by 0.9 per gain until its lowest value is >= 0 (the authors'; dqpid.core.grid).
GridFloor = Literal["clip", "shrink"]
StateKind = Literal["velocity", "error"]
RewardKind = Literal["joint", "per_dof", "iae", "rel"]
RewardWindow = Literal["end", "mean"]
QInit = Literal["pessimistic", "optimistic"]
UpdateRule = Literal["van_hasselt", "cross_max", "single"]
EpsilonReset = Literal["global", "table", "none"]
Factoring = Literal["joint", "per_dof"]
StateSpace = Literal["centroids", "single"]
GridKind = Literal["additive", "multiplicative", "hybrid"]
MemoryKey = Literal["table_state_action", "table_action"]
PresetName = Literal["original", "recommended"]
# random: the root centre drawn in [k_min, k_max] (the paper); autotune: the relay experiment
# run at the start of the run gives it; a tuple: those gains, one per gain of the gain vector.
InitialGains = Literal["random", "autotune"] | tuple[float, ...]


class AgentParams(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Learner settings. Defaults are the paper's constants with the textbook Double-Q update
    (`van_hasselt`); the `original` preset differs in `rule` alone (`cross_max`, the update the
    authors' code ran). A scenario's learner is always a preset plus its [agent] table."""

    # --- Double-Q update
    rule: UpdateRule = "van_hasselt"  # van_hasselt | cross_max (authors' code) | single (IQ-PID)
    alpha: float = 0.2  # learning rate
    gamma: float = 0.95  # discount factor
    q_init: QInit = "pessimistic"  # pessimistic: U(-1, -0.5]; optimistic: r_max / (1 - gamma)
    # --- exploration: eps = epsilon0 + epsilon1 * exp(-c / epsilon_tau)
    epsilon0: float = 0.02
    epsilon1: float = 0.3
    epsilon_tau: float = 60.0  # learning steps
    # global: one counter reset on refinement; table: per-table counters; none: never reset
    epsilon_reset: EpsilonReset = "global"
    # --- gains and their grids
    gain_form: GainForm = "pi"  # pi: (kp, ki) per DOF; pid: (kp, ki, kd) per DOF
    gain_param: GainParam = "ki"  # ki: (kp, ki) per DOF; ti: (Kp, Ti), Ti in s (authors' PI)
    initial_gains: InitialGains = "random"  # where the root grid is centred (see InitialGains)
    k_min: float = 0.0  # initial_gains "random": root centre drawn uniformly in [k_min, k_max]
    k_max: float = 2.0
    initial_floor: float = 0.0  # random root centre: each gain max(drawn, this) (authors: 0.31)
    k_step: float = 0.3  # root grid step s(1) (additive) or factor 1 + s(1) (multiplicative)
    # additive {c-s, c, c+s} | multiplicative {c/f, c, c*f}, f = 1 + s | hybrid: the larger step
    grid: GridKind = "additive"
    gain_floor: float = 0.01  # multiplicative grid: a zero centre is lifted to this value
    gain_max: float = 50.0  # ceiling for every gain (grids are clipped to [0, gain_max])
    grid_floor: GridFloor = "clip"  # values below 0: clip (ours) | shrink a child's step (authors')
    recentre: bool = False  # an edge action moves the grid (same step) instead of zooming
    l_max: int = 8  # maximum table depth
    # --- state
    state: StateKind = "velocity"  # velocity: filtered (v_x, w_z); error: ref - filtered
    state_space: StateSpace = "centroids"  # centroids (original) | single: one state per table
    state_scale: tuple[float, ...] = (1.0, 1.0)  # per-DOF divisor before distances (units)
    rho_root: float = 0.1  # state radius of the root table
    rho_min: float = 0.005  # state radius at depth l_max
    factoring: Factoring = "joint"  # joint: one learner for all gains; per_dof: one tree per DOF
    # --- reward
    reward: RewardKind = "joint"
    reward_window: RewardWindow = "end"  # end: state at step end; mean: mean over the step's ticks
    sigma: float = 0.035  # joint Gaussian width
    sigma_dof: tuple[float, ...] = (0.035, 0.035)  # per_dof Gaussian width per DOF (m/s, rad/s)
    band_rel: float = 0.05  # settling band = max(band_rel * |ref|, band_abs)
    band_abs: float = 0.02
    # --- temporal memory and learning
    n_invariance: int = 8  # equal consecutive memory comparisons that trigger refinement
    memory_key: MemoryKey = "table_state_action"
    warmup_steps: int = 8  # first steps only grow and update the root (no invariance check)
    learn_gate: bool = False  # skip learning on steps that start inside the settling band
    # --- replay
    minibatch: int = 32
    replay_capacity: int = 10_000
    cer: bool = False  # combined experience replay: the newest transition is always in a batch
    # --- oscillation guard (dqpid.core.oscillation). Why: in a limit cycle the step reward
    # depends on the cycle's phase, not on the gains, so the learner cannot find damping gains.
    osc_guard: bool = False  # a sustained oscillation moves the DOF's grid to damping gains
    osc_window: int = 12  # learning steps in which the crossings must happen
    osc_crossings: int = 3  # hysteresis zero crossings of the error that make an oscillation
    osc_amp: float = 6.0  # crossing threshold |e| > osc_amp * band (2 misfired on small ripple)
    osc_kp_up: bool = False  # damping gains also raise kp (ki/kp is what sets the cycle)
    osc_hold: int = 0  # decisions that hold the damped centre after a guard move (cycle decays)
    # --- no-harm guard (dqpid.core.guard). Why: from good starting gains, exploration can leave
    # the loop worse than it found it; the guard falls back to the best measured gains.
    no_harm: bool = False  # keep an incumbent per sub-learner; settled steps run it
    nh_eval: int = 20  # steps of a set-point segment that are costed (and its longest length)
    nh_window: int = 3  # explored segments per comparison with the incumbent
    nh_measure: int = 2  # segments that measure an incumbent
    nh_margin: float = 0.1  # relative cost margin for a revert or a promotion
    nh_change: float = 3.0  # the incumbent re-measured at this factor of its cost: plant changed
    nh_detune: float = 0.5  # after a change, every gain of the incumbent × this, ...
    nh_detunes: int = 3  # ... at most this many times while the cost stays that high
    # a back-off's factor for the integral gains ki (0: nh_detune, as every gain); lower
    # than nh_detune lengthens the integral time, as model-based rules do behind more delay
    # (0.4: chosen on husky-adapt and quadrotor-adapt, seeds 11..22, docs/spec-notes.md)
    nh_detune_ki: float = 0.4
    nh_change_measure: int = 0  # segments that measure a back-off (0: nh_measure)
    # further back-offs of a chain while each measures cheaper than the one before by
    # nh_margin (a line search along the back-off, since gains tuned before the change need
    # not be a good reference after it); 0: the chain stops below nh_change × its base cost
    nh_descend: int = 0
    # explored gains beyond a factor nh_trust of the incumbent's run the incumbent instead
    # (the trust region of the issue; 0: unbounded, the moves of one transient)
    nh_trust: float = 0.0
    # the first measure costing more than this (IAE per unit step, in steps): back off as after
    # a change, kept only while cheaper (0: never)
    nh_probe: float = 0.0


# The paper as its code ran it: cross_max was the update the authors actually implemented.
ORIGINAL = AgentParams(rule="cross_max")

# Chosen by measurement (docs/results.md): one tree per DOF over its own gains, a single state
# per table, learning only from excited steps, the relative window reward, a recentring hybrid
# grid (additive steps for small gains, factors for large ones) so gains can travel far from
# any random start, gamma 0.5, invariance on (table, action) with N = 4, and the oscillation
# guard: a limit cycle (quadrotor v_x with a large ki/kp) moves the DOF's grid to its lowest ki
# and highest kp and holds that centre for 5 steps while the cycle dies out.
RECOMMENDED = AgentParams(
    rule="van_hasselt",
    gamma=0.5,
    q_init="pessimistic",
    k_step=0.7,
    grid="hybrid",
    recentre=True,
    state="error",
    state_space="single",
    factoring="per_dof",
    reward="rel",
    reward_window="mean",
    n_invariance=4,
    memory_key="table_action",
    learn_gate=True,
    osc_guard=True,
    osc_kp_up=True,
    osc_hold=5,
)

PRESETS: dict[str, AgentParams] = {"original": ORIGINAL, "recommended": RECOMMENDED}


def preset(name: str) -> AgentParams:
    """The named preset; unknown names raise ValueError listing the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}") from None


def validate(params: AgentParams, n_dof: int) -> list[str]:
    """Problems with a parameter set as 'field: message' strings (empty when valid)."""
    problems: list[str] = []
    # Every float setting must be finite (a comparison like `x > 0` lets inf through and, as
    # `x <= 0`, NaN too); the range checks below then only ever see finite values.
    for field in params.__struct_fields__:
        value = getattr(params, field)
        bad = [v for v in (value if isinstance(value, tuple) else (value,))
               if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            problems.append(f"{field}: must be finite, got {bad[0]}")
    if problems:
        return problems

    def need(ok: bool, field: str, msg: str) -> None:
        if not ok:
            problems.append(f"{field}: {msg}")

    need(0 < params.alpha <= 1, "alpha", f"must be in (0, 1], got {params.alpha}")
    need(0 <= params.gamma < 1, "gamma", f"must be in [0, 1), got {params.gamma}")
    need(params.epsilon0 >= 0, "epsilon0", f"must be >= 0, got {params.epsilon0}")
    need(params.epsilon1 >= 0, "epsilon1", f"must be >= 0, got {params.epsilon1}")
    need(params.epsilon0 + params.epsilon1 <= 1, "epsilon1",
         f"epsilon0 + epsilon1 must be <= 1, got {params.epsilon0 + params.epsilon1:g}")
    need(params.epsilon_tau > 0, "epsilon_tau", f"must be > 0, got {params.epsilon_tau}")
    need(0 <= params.k_min <= params.k_max, "k_min", "need 0 <= k_min <= k_max")
    need(params.k_max <= params.gain_max, "k_max", "must be <= gain_max")
    need(params.k_step > 0, "k_step", f"must be > 0, got {params.k_step}")
    need(0 <= params.initial_floor <= params.gain_max, "initial_floor",
         f"must be in [0, gain_max = {params.gain_max:g}], got {params.initial_floor}")
    problems.extend(_gain_param_problems(params))
    if isinstance(params.initial_gains, tuple):
        n_gains = n_dof * (3 if params.gain_form == "pid" else 2)
        need(len(params.initial_gains) == n_gains, "initial_gains",
             f"needs {n_gains} values ({params.gain_form} gains of {n_dof} DOF, in the order "
             f"of the gain vector), got {len(params.initial_gains)}")
        outside = [f"[{i}] = {g:g}" for i, g in enumerate(params.initial_gains)
                   if not 0 <= g <= params.gain_max]
        need(not outside, "initial_gains",
             f"values must be in [0, gain_max = {params.gain_max:g}], got {', '.join(outside)}")
        need(params.gain_param == "ki" or all(g > 0 for g in params.initial_gains[1::2]),
             "initial_gains", "gain_param 'ti': every Ti (the second gain of a DOF) must be > 0")
    need(params.gain_floor > 0, "gain_floor", f"must be > 0, got {params.gain_floor}")
    need(1 <= params.l_max <= 64, "l_max", f"must be in [1, 64], got {params.l_max}")
    need(0 < params.rho_min <= params.rho_root, "rho_min", "need 0 < rho_min <= rho_root")
    need(len(params.state_scale) == n_dof, "state_scale",
         f"needs one value per tuned DOF ({n_dof}), got {len(params.state_scale)} "
         f"{list(params.state_scale)} (the preset's, unless [agent] sets it)")
    need(all(s > 0 for s in params.state_scale), "state_scale", "values must be > 0")
    need(len(params.sigma_dof) == n_dof, "sigma_dof",
         f"needs one value per tuned DOF ({n_dof}), got {len(params.sigma_dof)} "
         f"{list(params.sigma_dof)} (the preset's, unless [agent] sets it)")
    need(params.sigma > 0, "sigma", f"must be > 0, got {params.sigma}")
    need(all(s > 0 for s in params.sigma_dof), "sigma_dof", "values must be > 0")
    need(params.band_rel >= 0, "band_rel", f"must be >= 0, got {params.band_rel}")
    need(params.band_abs > 0, "band_abs", f"must be > 0, got {params.band_abs}")
    need(params.n_invariance >= 1, "n_invariance", "must be >= 1")
    need(params.warmup_steps >= 0, "warmup_steps", "must be >= 0")
    need(params.minibatch >= 0, "minibatch", "must be >= 0")
    need(params.replay_capacity >= 1, "replay_capacity", "must be >= 1")
    need(params.osc_window >= 1, "osc_window", f"must be >= 1, got {params.osc_window}")
    need(params.osc_crossings >= 1, "osc_crossings", f"must be >= 1, got {params.osc_crossings}")
    need(params.osc_amp > 0, "osc_amp", f"must be > 0, got {params.osc_amp}")
    need(params.osc_hold >= 0, "osc_hold", f"must be >= 0, got {params.osc_hold}")
    need(params.nh_eval >= 1, "nh_eval", f"must be >= 1, got {params.nh_eval}")
    need(params.nh_window >= 1, "nh_window", f"must be >= 1, got {params.nh_window}")
    need(params.nh_measure >= 1, "nh_measure", f"must be >= 1, got {params.nh_measure}")
    need(params.nh_change > 1, "nh_change", f"must be > 1, got {params.nh_change}")
    need(0 < params.nh_detune < 1, "nh_detune", f"must be in (0, 1), got {params.nh_detune}")
    need(0 <= params.nh_detune_ki < 1, "nh_detune_ki",
         f"must be in [0, 1) (0: nh_detune), got {params.nh_detune_ki}")
    need(params.nh_change_measure >= 0, "nh_change_measure",
         f"must be >= 0 (0: nh_measure), got {params.nh_change_measure}")
    need(params.nh_descend >= 0, "nh_descend", f"must be >= 0, got {params.nh_descend}")
    need(params.nh_trust == 0 or params.nh_trust > 1, "nh_trust",
         f"must be 0 (no bound) or > 1, got {params.nh_trust}")
    need(params.nh_probe >= 0, "nh_probe", f"must be >= 0 (0: never), got {params.nh_probe}")
    need(params.nh_detunes >= 0, "nh_detunes", f"must be >= 0, got {params.nh_detunes}")
    need(0 <= params.nh_margin < 1, "nh_margin", f"must be in [0, 1), got {params.nh_margin}")
    return problems


def _gain_param_problems(params: AgentParams) -> list[str]:
    """What the integral-time parametrization does not combine with."""
    if params.gain_param == "ki":
        return []
    problems = []
    if params.gain_form != "pi":
        problems.append(f"gain_param: 'ti' is the authors' PI (Kp, Ti) and needs gain_form "
                        f"'pi', got {params.gain_form!r}")
    if params.no_harm:
        problems.append("gain_param: 'ti' does not combine with no_harm (its detuning scales "
                        "every gain down, which raises the integral action of a Ti)")
    return problems
