"""Replay memories (kdqn_sumo/learning/replay.py): the sum tree and proportional prioritized replay."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from kdqn_sumo.learning import learner
from kdqn_sumo.learning.replay import PrioritizedReplayMemory, ReplayMemory, SumTree


def test_the_learner_still_exports_the_replay_memory() -> None:
    assert learner.ReplayMemory is ReplayMemory
    assert learner.PrioritizedReplayMemory is PrioritizedReplayMemory


def test_sum_tree_sums_and_finds_by_cumulative_mass() -> None:
    tree = SumTree(5)  # not a power of two: 8 leaves, 3 of them always 0
    assert (tree.leaves, tree.depth) == (8, 3)
    tree.set(np.arange(5), np.array([1.0, 0.0, 2.0, 3.0, 4.0]))
    assert tree.total == 10.0
    assert tree.nodes[2] == 6.0 and tree.nodes[3] == 4.0  # the root's two halves
    # cumulative intervals: [0,1) -> 0, (leaf 1 empty), [1,3) -> 2, [3,6) -> 3, [6,10) -> 4
    mass = np.array([0.0, 0.999, 1.0, 2.5, 3.0, 5.99, 6.0, 9.99, 10.0, 11.0])
    assert tree.find(mass).tolist() == [0, 0, 2, 2, 3, 3, 4, 4, 4, 4]
    tree.set(np.array([4, 4]), np.array([7.0, 0.5]))  # with repeats the last value wins
    assert tree.values(4) == 0.5 and tree.total == 6.5


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.sampled_from([0.0, 1e-6, 0.3, 1.0, 7.5]), min_size=1, max_size=40),
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30),
)
def test_sum_tree_descent_never_lands_on_an_empty_leaf(values: list[float], u: list[float]):
    if sum(values) == 0.0:
        values[0] = 1.0
    tree = SumTree(len(values))
    tree.set(np.arange(len(values)), np.array(values))
    rebuilt = SumTree(len(values))
    rebuilt.nodes[rebuilt.leaves : rebuilt.leaves + len(values)] = values
    rebuilt.rebuild()
    assert np.array_equal(tree.nodes, rebuilt.nodes)  # a function of the leaves alone
    mass = np.array(u) * tree.total
    leaf = tree.find(mass)
    assert ((0 <= leaf) & (leaf < len(values))).all()
    assert (tree.values(leaf) > 0).all()
    cum = np.concatenate([[0.0], np.cumsum(values)])
    inside = mass < tree.total * (1 - 1e-9)
    # where rounding is no matter, the leaf's interval holds the mass
    lo, hi = cum[leaf], cum[leaf + 1]
    assert (
        (lo[inside] <= mass[inside] * (1 + 1e-12)) & (mass[inside] <= hi[inside] * (1 + 1e-12))
    ).all()


def _memory(n: int, capacity: int = 16, alpha: float = 1.0) -> PrioritizedReplayMemory:
    mem = PrioritizedReplayMemory(capacity, 2, alpha=alpha, eps=1e-6)
    for i in range(n):
        mem.add(np.array([i, 0.0]), i % 2, float(i), np.array([i + 1, 0.0]), False)
    return mem


@pytest.mark.parametrize("alpha", [1.0, 0.5])
def test_sampling_frequencies_are_proportional_to_priority_to_the_alpha(alpha: float) -> None:
    mem = _memory(5, capacity=8, alpha=alpha)
    td = np.array([1.0, 2.0, 3.0, 4.0, 0.0])
    mem.update_priorities(np.arange(5), td)
    p = (np.abs(td) + 1e-6) ** alpha
    expected = p / p.sum()
    assert np.allclose(mem.probabilities(np.arange(5)), expected)
    rng = np.random.default_rng(0)
    counts = np.zeros(5)
    for _ in range(200):
        s = mem.sample_prioritized(64, rng, beta=0.4)
        counts += np.bincount(s.indices, minlength=5)
        # the batch is the memory's transitions at those indices
        assert torch.equal(s.batch.obs[:, 0], torch.tensor(s.indices, dtype=torch.float32))
    freq = counts / counts.sum()
    assert np.abs(freq - expected).max() < 0.01, (freq, expected)
    # priority eps: (1e-6)^alpha / sum, i.e. 1e-7 (alpha 1) or 1.6e-4 (alpha 0.5) of the draws
    assert counts[4] <= (0 if alpha == 1.0 else 10)


def test_importance_sampling_weights_are_normalised_by_the_batch_max() -> None:
    mem = _memory(6, alpha=0.6)
    mem.update_priorities(np.arange(6), np.array([0.5, 1.0, 2.0, 4.0, 8.0, 0.1]))
    s = mem.sample_prioritized(32, np.random.default_rng(3), beta=0.7)
    probs = (np.abs([0.5, 1.0, 2.0, 4.0, 8.0, 0.1]) + 1e-6) ** 0.6
    probs /= probs.sum()
    w = (6 * probs[s.indices]) ** -0.7
    assert torch.allclose(s.weights, torch.tensor(w / w.max(), dtype=torch.float32))
    assert float(s.weights.max()) == 1.0 and s.weights.dtype == torch.float32
    # beta 0: no correction; uniform priorities: all weights 1
    assert torch.equal(mem.sample_prioritized(8, np.random.default_rng(0), 0.0).weights,
                       torch.ones(8))  # fmt: skip
    assert torch.equal(_memory(4).sample_prioritized(8, np.random.default_rng(0), 1.0).weights,
                       torch.ones(8))  # fmt: skip


def test_new_transitions_enter_at_the_largest_priority() -> None:
    mem = _memory(3, capacity=4, alpha=0.5)
    assert mem.tree.values(slice(0, 3)).tolist() == [1.0, 1.0, 1.0]  # max priority 1 at first
    mem.update_priorities(np.array([0, 1, 2]), np.array([-9.0, 0.25, 0.0]))
    assert mem.max_priority == pytest.approx(9.0 + 1e-6)
    assert mem.tree.values(1) == pytest.approx((0.25 + 1e-6) ** 0.5)
    mem.add(np.zeros(2), 0, 0.0, np.zeros(2), False)
    assert mem.tree.values(3) == pytest.approx((9.0 + 1e-6) ** 0.5)
    mem.add(np.zeros(2), 0, 0.0, np.zeros(2), False)  # the ring overwrites slot 0, priority too
    assert mem.pos == 1 and len(mem) == 4
    assert mem.tree.values(0) == pytest.approx((9.0 + 1e-6) ** 0.5)
    # slots 0 and 3 at 9 (new), 1 at 0.25, 2 at 0 (+ eps), each to the power 0.5
    assert mem.tree.total == pytest.approx(2 * 3.0 + (0.25 + 1e-6) ** 0.5 + 1e-3)


def test_same_generator_same_draws_and_the_state_round_trip() -> None:
    mem = _memory(12, capacity=10)  # wrapped around once
    mem.update_priorities(np.arange(10), np.linspace(0.1, 3.0, 10))
    a = mem.sample_prioritized(16, np.random.default_rng(5), 0.5)
    b = mem.sample_prioritized(16, np.random.default_rng(5), 0.5)
    assert np.array_equal(a.indices, b.indices) and torch.equal(a.weights, b.weights)
    other = PrioritizedReplayMemory(10, 2, alpha=1.0, eps=1e-6)
    other.load_state_dict(mem.state_dict())
    assert np.array_equal(other.tree.nodes, mem.tree.nodes)
    assert (other.max_priority, other.pos, len(other)) == (mem.max_priority, mem.pos, len(mem))
    c = other.sample_prioritized(16, np.random.default_rng(5), 0.5)
    assert np.array_equal(a.indices, c.indices) and torch.equal(a.weights, c.weights)
    assert all(torch.equal(x, y) for x, y in zip(a.batch, c.batch, strict=True))
    with pytest.raises(ValueError, match="priorities"):  # a uniform memory's state
        other.load_state_dict(ReplayMemory(10, 2).state_dict())
    with pytest.raises(ValueError, match="empty"):
        PrioritizedReplayMemory(4, 2, 0.6, 1e-6).sample_prioritized(2, np.random.default_rng(), 1)
