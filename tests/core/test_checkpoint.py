"""Checkpoints: exact round trips, and clear errors for corrupt, truncated or foreign files."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dqpid.core import checkpoint
from dqpid.core.agent import Agent
from dqpid.core.checkpoint import load_checkpoint, save_checkpoint
from dqpid.core.params import ORIGINAL, RECOMMENDED, AgentParams
from dqpid.errors import CheckpointError
from tests.core.toy_plant import ToyLoop


def advance(agent: Agent, loop: ToyLoop, obs: Any, n: int) -> Any:
    for _ in range(n):
        obs = loop.run(agent.act(obs))
        agent.learn(agent.observe(obs))
    return obs


def assert_same(a: Agent, b: Agent) -> None:
    assert a.status() == b.status()
    for sa, sb in zip(a.subs, b.subs, strict=True):
        assert len(sa.tree.tables) == len(sb.tree.tables)
        for ta, tb in zip(sa.tree.tables, sb.tree.tables, strict=True):
            np.testing.assert_array_equal(ta.qa, tb.qa)
            np.testing.assert_array_equal(ta.qb, tb.qb)
            np.testing.assert_array_equal(ta.centroids, tb.centroids)
            assert ta.children == tb.children


def continue_both(a: Agent, b: Agent, loop: ToyLoop, obs: Any, n: int) -> None:
    loop_b, obs_b = loop.clone(), obs
    for _ in range(n):
        ga, gb = a.act(obs), b.act(obs_b)
        np.testing.assert_array_equal(ga, gb)
        obs, obs_b = loop.run(ga), loop_b.run(gb)
        a.learn(a.observe(obs))
        b.learn(b.observe(obs_b))
    assert_same(a, b)


NO_HARM = msgspec.structs.replace(RECOMMENDED, no_harm=True, nh_eval=5, nh_window=2,
                                  nh_measure=1)


@pytest.mark.parametrize("p", [ORIGINAL, RECOMMENDED, NO_HARM],
                         ids=["original", "recommended", "no-harm"])
def test_round_trip_continues_bit_identically(p: AgentParams, tmp_path: Path) -> None:
    a, loop = Agent(p, seed=21, learner_id="x1"), ToyLoop(seed=4)
    obs = advance(a, loop, loop.initial(), 120)
    save_checkpoint(a, tmp_path / "a.npz")
    b = load_checkpoint(tmp_path / "a.npz")
    assert b.learner_id == "x1" and b.params == p and len(b.buffer) == len(a.buffer)
    assert_same(a, b)
    for sa, sb in zip(a.subs, b.subs, strict=True):
        assert sa.guard == sb.guard and (sa.guard is None) == (p is not NO_HARM)
    if p is NO_HARM:  # the guard had something to save: it judged segments
        assert sum(s.guard.reverts + s.guard.promotions for s in a.subs if s.guard) > 0
    continue_both(a, b, loop, obs, 60)


@pytest.mark.parametrize("stage", ["acted", "observed"])
def test_round_trip_with_a_pending_decision(stage: str, tmp_path: Path) -> None:
    a, loop = Agent(ORIGINAL, seed=5), ToyLoop(seed=5)
    obs = advance(a, loop, loop.initial(), 30)
    g = a.act(obs)
    obs_next = loop.run(g)
    if stage == "observed":
        a.observe(obs_next)
    save_checkpoint(a, tmp_path / "p.npz")
    b = load_checkpoint(tmp_path / "p.npz")
    assert b.pending is not None and b.pending.seq == 30
    np.testing.assert_array_equal(b.gains, g)
    ra, rb = a.learn(a.observe(obs_next)), b.learn(b.observe(obs_next))
    assert ra == rb
    continue_both(a, b, loop, obs_next, 20)


def test_fresh_agent_round_trip(tmp_path: Path) -> None:
    a = Agent(RECOMMENDED, seed=1)
    save_checkpoint(a, tmp_path / "f.npz")
    b = load_checkpoint(tmp_path / "f.npz")
    np.testing.assert_array_equal(a.root_gains, b.root_gains)
    loop = ToyLoop(seed=1)
    continue_both(a, b, loop, loop.initial(), 15)


OPTIONS = st.fixed_dictionaries(
    {
        "factoring": st.sampled_from(["joint", "per_dof"]),
        "state": st.sampled_from(["velocity", "error"]),
        "state_space": st.sampled_from(["centroids", "single"]),
        "grid": st.sampled_from(["additive", "multiplicative"]),
        "recentre": st.booleans(),
        "epsilon_reset": st.sampled_from(["global", "table", "none"]),
        "reward": st.sampled_from(["joint", "per_dof", "iae", "rel"]),
        "learn_gate": st.booleans(),
        "cer": st.booleans(),
        "n_invariance": st.integers(1, 4),
        "warmup_steps": st.integers(0, 8),
        "minibatch": st.integers(0, 8),
    }
)


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(options=OPTIONS, before=st.integers(0, 40), seed=st.integers(0, 10_000))
def test_round_trip_property(
    options: dict[str, Any], before: int, seed: int, tmp_path: Path
) -> None:
    p = msgspec.structs.replace(ORIGINAL, **options)
    a, loop = Agent(p, seed=seed), ToyLoop(seed=seed, segment_steps=7)
    obs = advance(a, loop, loop.initial(), before)
    path = tmp_path / f"h{seed}.npz"
    save_checkpoint(a, path)
    continue_both(a, load_checkpoint(path), loop, obs, 12)


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    a, loop = Agent(ORIGINAL, seed=2), ToyLoop(seed=2)
    advance(a, loop, loop.initial(), 40)
    path = tmp_path / "c.npz"
    save_checkpoint(a, path)
    return path


def test_the_file_is_a_plain_npz_without_pickles(saved: Path) -> None:
    with np.load(saved, allow_pickle=False) as npz:
        assert {"header", "checksum", "s0.t0.qa"} <= set(npz.files)
        assert all(npz[k].dtype != object for k in npz.files)
        header = msgspec.json.decode(npz["header"].tobytes())
    assert header["format"] == "dqpid-checkpoint" and header["version"] == 1


def test_flipped_byte_is_detected(saved: Path) -> None:
    data = bytearray(saved.read_bytes())
    data[len(data) // 2] ^= 0xFF
    saved.write_bytes(bytes(data))
    with pytest.raises(CheckpointError):
        load_checkpoint(saved)


def test_edited_array_fails_the_checksum(saved: Path) -> None:
    with np.load(saved, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["s0.t0.qa"] = arrays["s0.t0.qa"] + 1.0
    np.savez(saved, **arrays)
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        load_checkpoint(saved)


def test_truncated_file(saved: Path) -> None:
    saved.write_bytes(saved.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(saved)


def test_foreign_npz_and_missing_file(tmp_path: Path) -> None:
    other = tmp_path / "other.npz"
    np.savez(other, weights=np.zeros(3))
    with pytest.raises(CheckpointError, match="no 'header' entry"):
        load_checkpoint(other)
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "missing.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(tmp_path / "text.npz")


def test_other_format_or_version(saved: Path) -> None:
    with np.load(saved, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    header = msgspec.json.decode(arrays["header"].tobytes())
    header["version"] = 2
    arrays["header"] = np.frombuffer(msgspec.json.encode(header), dtype=np.uint8)
    arrays["checksum"] = np.frombuffer(checkpoint._checksum(arrays), dtype=np.uint8)
    np.savez(saved, **arrays)
    with pytest.raises(CheckpointError, match="version 1, got 'dqpid-checkpoint' version 2"):
        load_checkpoint(saved)


def test_atomic_write_leaves_the_old_file_on_failure(
    saved: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = saved.read_bytes()

    def broken(f: io.BufferedWriter, **arrays: Any) -> None:
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(Agent(ORIGINAL, seed=3), saved)
    assert saved.read_bytes() == before
    assert [p.name for p in saved.parent.iterdir()] == [saved.name]  # no temp file left


def test_round_trip_with_integral_time_gains(tmp_path: Path) -> None:
    p = msgspec.structs.replace(ORIGINAL, gain_param="ti", grid_floor="shrink",
                                initial_floor=0.31)
    a, loop = Agent(p, seed=5, learner_id="ti"), ToyLoop(seed=2, gain_param="ti")
    assert np.all(a.root_gains >= 0.31)
    obs = advance(a, loop, loop.initial(), 100)
    save_checkpoint(a, tmp_path / "ti.npz")
    b = load_checkpoint(tmp_path / "ti.npz")
    assert b.params == p and b.params.gain_param == "ti"
    assert_same(a, b)
    continue_both(a, b, loop, obs, 40)
