"""The relay experiment on a plant with a known answer, and the autotune prefix of a run."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from dqpid.errors import PlantError
from dqpid.plants.autotune import autotune_steps, starts_with_autotune
from dqpid.plants.loop import ControlLoop
from dqpid.plants.relay import Relay, ziegler_nichols
from tests.plants.plant_helpers import MakeScenario


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_a_pure_delay_oscillates_at_twice_its_delay_with_the_relays_amplitude(delay: int) -> None:
    """y(k) = u(k - delay + 1): the relay's square wave comes back `delay` ticks late, so the
    period is 2·delay ticks, the amplitude h and Ku = 4h/(π·h) = 4/π."""
    h, dt = 0.1, 0.1
    relay = Relay([0.0], [h], u_max=[1.0], ticks=200, y=[0.01])
    line = [np.zeros(1)] * delay
    y = np.zeros(1)
    while not relay.done:
        line = [*line[1:], relay.command(y).copy()]
        y = line[0]
        relay.measured(y)
    result = relay.result(dt, "pi")
    assert result.amplitude == pytest.approx((h,))
    assert result.pu_s == pytest.approx((2 * delay * dt,))
    assert result.ku == pytest.approx((4 / math.pi,))
    assert result.gains == pytest.approx(ziegler_nichols(4 / math.pi, 2 * delay * dt, "pi"))


def test_a_relay_that_never_switches_says_which_dof() -> None:
    relay = Relay([0.0, 0.0], [0.1, 0.1], u_max=[1.0, 1.0], ticks=50, y=[0.01, 0.01])
    while not relay.done:
        relay.command(np.array([0.0, 5.0]))  # DOF 1 stays far above its set point
        relay.measured(np.array([0.0, 5.0]))
    with pytest.raises(PlantError, match="no sustained oscillation on DOF 0"):
        relay.oscillation(0.1)


def autotune_scenario(make_scenario: MakeScenario, **agent: object) -> object:
    schedule = [{"t_s": 0.0, "v_x": 0.3, "w_z": 0.2}, {"t_s": 10.0, "v_x": -0.2, "w_z": -0.3}]
    return make_scenario(raw={"setpoint": {"schedule": schedule},
                              "agent": {"initial_gains": "autotune", **agent},
                              "plant": {"kind": "husky", "noise_v_mps": 0.0,
                                        "noise_w_radps": 0.0,
                                        "changes": [{"t_s": 5.0, "kind": "friction",
                                                     "value": 0.5}]}})


def test_the_prefix_holds_the_first_set_point_and_learning_time_starts_after_it(
    make_scenario: MakeScenario,
) -> None:
    sc = autotune_scenario(make_scenario)
    assert starts_with_autotune(sc) and not starts_with_autotune(sc, "fixed-tuned")  # type: ignore[arg-type]
    loop = ControlLoop(sc, 0)  # type: ignore[arg-type]
    loop.reset()
    loop.start_autotune()
    prefix = []
    while loop.autotuning:
        prefix.append(loop.step(np.full(loop.n_gains, 9.0)))  # gains are ignored meanwhile
    assert len(prefix) == autotune_steps(sc) == 80  # type: ignore[arg-type]
    assert all(r.autotune and r.step == -1 and not r.changes for r in prefix)
    refs = np.concatenate([r.ref for r in prefix])
    assert np.all(refs == [0.3, 0.2])  # the schedule's change at 10 s waits for learning
    assert loop.prefix_s == pytest.approx(80.0) and loop.steps_done == 0
    tuned = loop.autotune_result
    assert tuned is not None and len(tuned.gains) == loop.n_gains
    assert all(0 <= g <= sc.agent.gain_max for g in tuned.gains)  # type: ignore[attr-defined]
    relay_ticks = np.concatenate([r.gains for r in prefix])[200:]
    assert np.all(relay_ticks == 0.0)  # no PID gains hold during the relay
    learning = [loop.step() for _ in range(12)]
    assert [r.step for r in learning] == list(range(12))
    assert np.all(learning[0].gains == tuned.gains)  # the PID holds the relay's gains
    # The change at 5 s of learning time and the set point at 10 s come after the prefix.
    changed = [r for r in learning if r.changes]
    assert len(changed) == 1 and changed[0].t_s[0] == pytest.approx(85.1)
    assert learning[10].ref[0] == pytest.approx([-0.2, -0.3])
    # Bumpless: the first PID command continues from the relay's last one.
    step = np.abs(learning[0].u[0] - prefix[-1].u[-1])
    assert np.all(step < 0.2 * np.asarray(sc.timing.u_max))  # type: ignore[attr-defined]


def test_start_autotune_only_right_after_reset(make_scenario: MakeScenario) -> None:
    loop = ControlLoop(autotune_scenario(make_scenario), 0)  # type: ignore[arg-type]
    loop.reset()
    loop.step()
    with pytest.raises(PlantError, match="must follow reset"):
        loop.start_autotune()


def test_without_autotune_the_loop_is_what_it_was(make_scenario: MakeScenario) -> None:
    sc = make_scenario()
    plain = ControlLoop(sc, 0)
    plain.reset()
    assert not plain.autotuning and plain.prefix_s == 0.0
    first = plain.step([1.0, 0.5, 1.0, 0.5])
    assert first.step == 0 and not first.autotune
    again = ControlLoop(msgspec.structs.replace(sc), 0)
    again.reset()
    assert np.array_equal(again.step([1.0, 0.5, 1.0, 0.5]).y_filt, first.y_filt)


def test_an_integral_time_loop_starts_from_the_relay_gains_as_kp_and_ti(
    make_scenario: MakeScenario,
) -> None:
    sc = autotune_scenario(make_scenario, gain_param="ti")
    loop = ControlLoop(sc, 0)  # type: ignore[arg-type]
    loop.reset()
    loop.start_autotune()
    while loop.autotuning:
        loop.step()
    tuned = loop.autotune_result
    assert tuned is not None
    # Ziegler-Nichols PI: kp = 0.45 Ku, ki = 0.54 Ku / Pu, so Ti = kp / ki = Pu / 1.2
    kp, ti = np.asarray(tuned.gains[0::2]), np.asarray(tuned.gains[1::2])
    np.testing.assert_allclose(kp, np.minimum(0.45 * np.asarray(tuned.ku), 50.0))
    np.testing.assert_allclose(ti, np.asarray(tuned.pu_s) / 1.2)
    assert np.all(loop.step().gains == tuned.gains)  # the PID holds them as (Kp, Ti)
    with pytest.raises(PlantError, match="every Ti"):
        loop.step([1.0, 0.5, 1.0, 0.0])
