"""The plant-side low-level loop: incremental PID and measurement filter at 10 Hz on a plant.

Per tick, exactly (spec "Timing"): measure (the filtered value) → error = ref − filtered → PID →
apply the command for the tick → update the filter with the raw (noisy) measurement taken at
the end of the tick. A learning step is `ticks_per_step` ticks with one gain vector held; the
PID history is never reset between steps (bumpless gain changes). Set points follow
`scenario.setpoint.segments()` in simulated seconds from the start of learning; plant changes
apply at the first tick whose start time reaches their t_s. There is one PID, set point and
measurement per tuned DOF (`scenario.dofs`, the plant's `plant.dofs`), in that order.

Per-tick arrays in `StepResult` are sampled at the end of each tick: t_s is that time, ref the
set point that was in force during the tick, y_* the measurement at its end, u the PID output
(u_applied the command the plant actually got, which differs under a delay change).

Autotune (`start_autotune()` right after `reset()`): the run begins with a relay experiment on
this loop (dqpid.plants.relay), before learning: `AUTOTUNE_APPROACH_S` of a conservative PI
that brings the loop to the first set point, then the relay for `AUTOTUNE_RELAY_S`, rounded up
to whole learning steps (`autotune_steps`). Those steps hold the first set point and apply no
plant change; learning time, for the set-point schedule and the changes, starts when they end
(`prefix_s`). Their results have `autotune=True` and do not count as learning steps. The PID
then holds the Ziegler–Nichols gains (clipped to [0, gain_max]) and continues from the relay's
last command, bumplessly; `autotune_result` has them.

Seeding follows Gymnasium: `reset(seed)` starts a new noise stream from that seed; `reset()`
without a seed continues the current stream (the first reset uses the constructor's seed).
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.core.observation import StepObservation
from dqpid.core.pid import (
    IncrementalPid,
    MeasurementFilter,
    gains_per_dof,
    to_gain_param,
)
from dqpid.errors import PlantError
from dqpid.plants.autotune import (
    AUTOTUNE_APPROACH_GAINS,
    AUTOTUNE_APPROACH_S,
    AUTOTUNE_RELAY_H,
    autotune_steps,
)
from dqpid.plants.disturbance import DisturbedPlant
from dqpid.plants.gain_check import vet_gains
from dqpid.plants.loop_step import PER_DOF, StepResult
from dqpid.plants.registry import make_simulator
from dqpid.plants.relay import Relay, RelayResult
from dqpid.plants.simulator import measure
from dqpid.schemas.plant import PlantChange
from dqpid.schemas.scenario import Scenario

Array = NDArray[np.float64]
_SEG_EPS_S = 1e-9
class ControlLoop:
    """PID + filter + disturbed plant of one scenario, stepped one learning step at a time."""

    def __init__(self, scenario: Scenario, seed: int | np.random.SeedSequence):
        t = scenario.timing
        self.scenario = scenario
        self.dt_s = t.control_dt_s
        self.ticks_per_step = t.ticks_per_step
        self.dofs = scenario.dofs
        self.n_dof = n = len(self.dofs)
        self.n_gains = n * gains_per_dof(scenario.agent.gain_form)
        self.plant = DisturbedPlant(make_simulator(scenario.plant, t.control_dt_s), scenario.plant)
        self.pid = IncrementalPid(n, t.control_dt_s, t.u_max, scenario.agent.gain_form,
                                  scenario.agent.gain_param)
        self.filter = MeasurementFilter(n, t.filter_alpha)
        self._widths = {k: n for k in PER_DOF} | {"pose": 6}
        segments = scenario.setpoint.segments()
        self._seg_t = [s.t_s for s in segments]
        self._seg_ref = [np.array(s.values(self.dofs), dtype=np.float64) for s in segments]
        self._seed = _as_seed_sequence(seed)
        self._rng: np.random.Generator | None = None
        self._ready = False
        self._y_before_step = np.zeros(n)
        self._tick = 0
        self._step = 0
        self.prefix_s = 0.0  # simulated s before learning starts (an autotune prefix)
        self._prefix_ticks = 0
        self._approach_ticks = 0
        self._relay: Relay | None = None
        self.autotune_result: RelayResult | None = None

    @property
    def t_s(self) -> float:
        """Simulated time since reset (the autotune prefix included)."""
        return float(self._tick * self.dt_s)

    @property
    def autotuning(self) -> bool:
        """Whether the next step is one of the autotune prefix."""
        return self._tick < self._prefix_ticks

    @property
    def steps_done(self) -> int:
        return self._step

    def ref_at(self, t_s: float) -> Array:
        """Set point in force at simulated time t_s (the first one during a prefix)."""
        i = bisect.bisect_right(self._seg_t, t_s - self.prefix_s + _SEG_EPS_S) - 1
        return self._seg_ref[max(i, 0)].copy()

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> StepObservation:
        """Nominal plant at rest, PID and filter history zero, gains zero; the first observation."""
        if seed is not None:
            self._seed = _as_seed_sequence(seed)
            self._rng = None
        if self._rng is None:
            self._rng = np.random.default_rng(self._seed)
        self.plant.reset(self._rng)
        self.pid.reset()
        self.pid.set_gains(self._off_gains())
        self.filter.reset()
        self._tick = self._step = 0
        self.prefix_s, self._prefix_ticks, self._relay, self.autotune_result = 0.0, 0, None, None
        self._ready = True
        return StepObservation.initial(self.filter.y.copy(), self.ref_at(0.0))

    def _off_gains(self) -> Array:
        """Gains that do nothing: all zero (a Ti cannot be 0: gain_max, with Kp = 0 all the
        same)."""
        gains = np.zeros(self.n_gains)
        if self.scenario.agent.gain_param == "ti":
            gains[1::2] = self.scenario.agent.gain_max
        return gains

    def start_autotune(self) -> None:
        """Begin the run with the autotune prefix (see the module docstring); after reset()."""
        if self._tick != 0 or not self._ready:
            raise PlantError("start_autotune() must follow reset(), before any step")
        steps = autotune_steps(self.scenario)
        self._prefix_ticks = steps * self.ticks_per_step
        self._approach_ticks = round(AUTOTUNE_APPROACH_S / self.dt_s)
        self.prefix_s = self._prefix_ticks * self.dt_s
        agent = self.scenario.agent
        per_dof = list(AUTOTUNE_APPROACH_GAINS) + [0.0] * (gains_per_dof(agent.gain_form) - 2)
        if agent.gain_param == "ti":  # the approach PI is given as (kp, ki)
            per_dof = to_gain_param(per_dof, "ti", agent.gain_max).tolist()
        self.pid.set_gains(per_dof * self.n_dof)

    def observation(self) -> StepObservation:
        """What the learner sees now, before its first decision (e.g. after the prefix)."""
        return StepObservation.initial(self.filter.y.copy(), self.ref_at(self.t_s))

    def step(self, gains: ArrayLike | None = None) -> StepResult:
        """Run one learning step with these gains (None: hold the last gains given).

        Bad gains raise PlantError before anything runs. A PlantError from the plant (unstable
        state, non-finite command) leaves the loop unusable until `reset()`.
        """
        if not self._ready:
            raise PlantError("ControlLoop.step() before reset() (or after a plant failure): "
                             "call reset() first")
        autotune = self.autotuning
        if gains is not None and not autotune:
            self.pid.set_gains(self.check_gains(gains))
        n = self.ticks_per_step
        rec = {k: np.empty((n, w)) for k, w in self._widths.items()}
        changes: list[PlantChange] = []
        first_tick = self._tick
        self._ready = False  # until the step completes
        held = np.empty((n, self.n_gains))
        for k in range(n):
            relay_tick = self._approach_ticks <= self._tick < self._prefix_ticks
            if self._tick < self._prefix_ticks:
                self._autotune_tick(k, rec)
            else:
                changes.extend(self._run_tick(k, rec))
            held[k] = 0.0 if relay_tick else self.pid.gains  # no PID gains hold in the relay
        self._ready = True
        if not autotune:
            self._step += 1
        return StepResult(
            step=self._step - 1 if not autotune else -1,
            t_s=(first_tick + 1 + np.arange(n, dtype=np.float64)) * self.dt_s,
            gains=held,
            e_start=rec["ref"][0] - self._y_before_step,
            ref_next=self.ref_at(self.t_s),
            changes=tuple(changes),
            autotune=autotune,
            **rec,
        )

    def _autotune_tick(self, k: int, rec: dict[str, Array]) -> None:
        """A tick of the prefix: the approach PI, then the relay; at the relay's end the PID
        takes its Ziegler–Nichols gains and continues from the relay's last command."""
        if self._tick < self._approach_ticks:
            self._run_tick(k, rec)
            return
        if self._relay is None:  # the approach is over: the relay starts from its command
            u_max = np.broadcast_to(np.asarray(self.scenario.timing.u_max, float), (self.n_dof,))
            self._relay = Relay(self.ref_at(self.t_s), AUTOTUNE_RELAY_H * u_max, u_max=u_max,
                                ticks=self._prefix_ticks - self._tick, y=self.filter.y,
                                bias=self.pid.u)
        if k == 0:
            self._y_before_step = self.filter.y.copy()
        ref = self.ref_at(self._tick * self.dt_s)
        u = self._relay.command(self.filter.y).copy()
        reading, measured, applied = self.plant.tick(u)
        self._tick += 1
        rec["ref"][k], rec["y_raw"][k], rec["u"][k] = ref, measured, u
        rec["y_filt"][k] = self.filter.update(measured)
        self._relay.measured(self.filter.y)
        rec["y_true"][k] = measure(reading, self.dofs)
        rec["u_applied"][k] = applied
        rec["pose"][k] = reading.pose
        if self._relay.done:
            self._finish_autotune(ref)

    def _finish_autotune(self, ref: Array) -> None:
        assert self._relay is not None
        agent = self.scenario.agent
        result = self._relay.result(self.dt_s, agent.gain_form)
        # Ziegler–Nichols gives (kp, ki): the PID and the learner take them in gain_param's form
        gains = to_gain_param(result.gains, agent.gain_param, agent.gain_max)
        self.autotune_result = dataclasses.replace(result, gains=tuple(gains.tolist()))
        self.pid.set_gains(self.check_gains(gains))
        error = ref - self.filter.y
        self.pid.u, self.pid.e1, self.pid.e2 = self._relay.us[-1].copy(), error, error.copy()

    def _run_tick(self, k: int, rec: dict[str, Array]) -> tuple[PlantChange, ...]:
        """Tick k of the step: measure → error → PID → apply → filter; fills row k of rec."""
        t0 = self._tick * self.dt_s
        changes = self.plant.apply_due_changes(t0 - self.prefix_s) if self._tick >= \
            self._prefix_ticks else ()
        ref = self.ref_at(t0)
        if k == 0:
            self._y_before_step = self.filter.y.copy()
        error = ref - self.filter.y
        u = self.pid.update(error)
        if not np.all(np.isfinite(u)):
            raise PlantError(f"PID output is not finite ({u.tolist()}) with gains "
                             f"{self.pid.gains.tolist()} and error {error.tolist()}")
        reading, measured, applied = self.plant.tick(u)
        self._tick += 1
        rec["ref"][k], rec["y_raw"][k], rec["u"][k] = ref, measured, u
        rec["y_filt"][k] = self.filter.update(measured)
        rec["y_true"][k] = measure(reading, self.dofs)
        rec["u_applied"][k] = applied
        rec["pose"][k] = reading.pose
        return tuple(changes)

    def check_gains(self, gains: ArrayLike) -> Array:
        """Gains as a float vector, or PlantError saying what is wrong with them."""
        arr, _, message = self.vet_gains(gains)
        if arr is None:
            raise PlantError(message)
        return arr

    def vet_gains(self, gains: ArrayLike, gain_max: float = math.inf
                  ) -> tuple[Array | None, str, str]:
        """(gains, "", "") if they may reach the actuators, else (None, reason, message): the
        reason is the counter a service adds the refusal to (`dqpid.plants.gain_check`)."""
        agent = self.scenario.agent
        return vet_gains(gains, self.n_dof, agent.gain_form, agent.gain_param, self.dt_s,
                         gain_max)



def _as_seed_sequence(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return np.random.SeedSequence(int(seed))
    raise PlantError(f"seed must be an int >= 0 or a SeedSequence, got {seed!r}")
