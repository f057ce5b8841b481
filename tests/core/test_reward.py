"""Step rewards by hand: Gaussian joint / per-DOF, iae, rel, windows, factoring, the band."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from dqpid.core.reward import SetPointTracker, settling_band, step_rewards

BASE: dict[str, Any] = dict(
    sigma=0.035,
    sigma_dof=(0.035, 0.1),
    band_rel=0.05,
    band_abs=0.02,
    delta_ref=(0.0, 0.0),
)


def rewards(kind: str, factoring: str, how: str, e_ticks: Any, **kw: Any) -> tuple[float, ...]:
    args = {**BASE, "e_start": (0.0, 0.0), "ref_step": (0.3, 0.1), **kw}
    return step_rewards(kind=kind, factoring=factoring, how=how, e_ticks=e_ticks, **args)  # type: ignore[arg-type]


def test_settling_band() -> None:
    np.testing.assert_allclose(settling_band([0.33, -0.19, 1.0], 0.05, 0.02), [0.02, 0.02, 0.05])


@pytest.mark.parametrize(
    "norm, expected", [(0.01, 0.92), (0.02, 0.70), (0.05, -0.28), (0.1, -0.97)]
)
def test_joint_gaussian_matches_the_original_sample_values(norm: float, expected: float) -> None:
    (r,) = rewards("joint", "joint", "end", [[norm, 0.0]])
    assert r == pytest.approx(expected, abs=0.01)


def test_joint_reads_the_last_tick_with_end_window() -> None:
    (r,) = rewards("joint", "joint", "end", [[5.0, 5.0], [0.01, 0.02]])
    assert r == pytest.approx(-1 + 2 * math.exp(-0.0005 / 0.00245))


def test_mean_window_averages_the_per_tick_reward() -> None:
    (r,) = rewards("joint", "joint", "mean", [[0.0, 0.0], [5.0, 5.0]])
    assert r == pytest.approx((1.0 + (-1.0 + 2 * math.exp(-50 / 0.00245))) / 2)


def test_per_dof_gaussian_joint_factoring() -> None:
    (r,) = rewards("per_dof", "joint", "end", [[0.035, 0.0]])
    assert r == pytest.approx(-1 + (2 / 2) * (math.exp(-0.5) + 1.0))


def test_gaussian_kinds_per_dof_factoring_use_sigma_d() -> None:
    for kind in ("joint", "per_dof"):
        r = rewards(kind, "per_dof", "end", [[0.035, 0.1]])
        assert r == pytest.approx((-1 + 2 * math.exp(-0.5),) * 2)


def test_rel_reward() -> None:
    # mean |e| = (0.05, 0.01); scale = max(|e_start|, band) = (0.2, 0.02)
    e = [[0.04, 0.0], [0.06, 0.02]]
    r = rewards("rel", "per_dof", "mean", e, e_start=(0.2, 0.005))
    assert r == pytest.approx((1 - 2 * 0.25, 1 - 2 * 0.5))
    (rj,) = rewards("rel", "joint", "mean", e, e_start=(0.2, 0.005))
    assert rj == pytest.approx((0.5 + 0.0) / 2)


def test_rel_end_window_uses_the_last_error() -> None:
    r = rewards("rel", "per_dof", "end", [[0.5, 0.5], [0.1, -0.01]], e_start=(0.2, 0.2))
    assert r == pytest.approx((0.0, 0.9))


def test_iae_reward_and_saturation() -> None:
    e = [[0.05, 0.01]]
    r = rewards("iae", "per_dof", "mean", e, delta_ref=(0.4, 0.01))
    assert r == pytest.approx((1 - 2 * 0.05 / 0.4, 0.0))  # Δref floored at the band 0.02
    r = rewards("iae", "per_dof", "mean", [[1.0, -1.0]], delta_ref=(0.4, 0.4))
    assert r == (-1.0, -1.0)


def test_no_ticks_is_an_error() -> None:
    with pytest.raises(ValueError, match="at least one tick"):
        rewards("joint", "joint", "end", np.zeros((0, 2)))


def test_set_point_tracker_keeps_delta_for_the_segment() -> None:
    tr = SetPointTracker(2)
    np.testing.assert_allclose(tr.update([0.3, 0.1], [0.3, 0.1]), [0.3, 0.1])  # first step
    np.testing.assert_allclose(tr.update([0.3, 0.1], [0.05, 0.01]), [0.3, 0.1])  # same segment
    np.testing.assert_allclose(tr.update([0.3, -0.2], [0.02, 0.29]), [0.3, 0.29])  # w changed
