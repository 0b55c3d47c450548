"""Replay memories of the DQN family: the uniform ring buffer and proportional prioritized replay.

:class:`ReplayMemory` is the uniform one of the paper's DQN (Sec. III-A). The learner's
``prioritized`` option replaces it by :class:`PrioritizedReplayMemory`, proportional prioritized
experience replay (Schaul, Quan, Antonoglou and Silver 2016, "Prioritized Experience Replay",
Sec. 3.3 and Alg. 1): transition i is drawn with probability P(i) = p_i^alpha / sum_k p_k^alpha,
p_i = |delta_i| + eps its last TD error, a new transition enters at the largest priority seen so
far (so that it is replayed at least once), and the bias of the non-uniform draw is corrected by
importance-sampling weights w_i = (N P(i))^-beta, normalised by the largest in the mini-batch
(Alg. 1, line 10), beta annealed linearly to 1 by the learner. The p_i^alpha sit in a
:class:`SumTree` (numpy arrays): a batch is drawn by one descent from the root, vectorised over
the batch (one numpy step per tree level, no Python loop over transitions), stratified as in the
paper (one draw from each of B equal segments of the total).

All randomness comes from the generator passed in (the agent's seeded one), so a seed fixes the
draws; checkpoints hold the stored transitions and priorities, and a restored memory draws what
the original would.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor


class ReplayBatch(NamedTuple):
    """A sampled mini-batch (torch tensors on the CPU)."""

    obs: Tensor  # (B, obs_dim) float32
    actions: Tensor  # (B,) int64
    rewards: Tensor  # (B,) float32
    next_obs: Tensor  # (B, obs_dim) float32
    dones: Tensor  # (B,) float32: 1 where the episode terminated at next_obs (not truncated)
    steps: Tensor | None = None  # (B,) float32: environment steps obs -> next_obs (n-step)


class ReplayMemory:
    """Fixed-capacity ring buffer of transitions (s, a, r, s', done, k) in numpy arrays; k is
    the number of environment steps from s to s' (r their discounted sum), 1 unless n-step."""

    def __init__(self, capacity: int, obs_dim: int) -> None:
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.actions = np.zeros(self.capacity, dtype=np.int64)
        self.rewards = np.zeros(self.capacity, dtype=np.float32)
        self.dones = np.zeros(self.capacity, dtype=np.float32)
        self.steps = np.ones(self.capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        steps: int = 1,
    ) -> None:
        """Store one transition. A truncated (time-limit) step is stored with done = 0, so that
        the target still bootstraps from s' (the episode did not end for the task)."""
        i = self.pos
        self.obs[i] = obs
        self.next_obs[i] = next_obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.dones[i] = float(terminated)
        self.steps[i] = steps
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def batch(self, idx: np.ndarray) -> ReplayBatch:
        """The transitions at ``idx``. ``torch.tensor`` copies into torch-owned (64-byte
        aligned) memory, which keeps the matmuls bitwise reproducible across runs."""
        return ReplayBatch(
            obs=torch.tensor(self.obs[idx]),
            actions=torch.tensor(self.actions[idx]),
            rewards=torch.tensor(self.rewards[idx]),
            next_obs=torch.tensor(self.next_obs[idx]),
            dones=torch.tensor(self.dones[idx]),
            steps=torch.tensor(self.steps[idx]),
        )

    def sample(self, batch_size: int, rng: np.random.Generator) -> ReplayBatch:
        """Uniform sample with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay memory")
        return self.batch(rng.integers(0, self.size, size=batch_size))

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "capacity": self.capacity,
            "obs_dim": self.obs_dim,
            "pos": self.pos,
            "size": n,
            "obs": torch.from_numpy(self.obs[:n].copy()),
            "next_obs": torch.from_numpy(self.next_obs[:n].copy()),
            "actions": torch.from_numpy(self.actions[:n].copy()),
            "rewards": torch.from_numpy(self.rewards[:n].copy()),
            "dones": torch.from_numpy(self.dones[:n].copy()),
            "steps": torch.from_numpy(self.steps[:n].copy()),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if (state["capacity"], state["obs_dim"]) != (self.capacity, self.obs_dim):
            raise ValueError(
                f"replay memory shape mismatch: checkpoint {state['capacity']}x{state['obs_dim']}, "
                f"learner {self.capacity}x{self.obs_dim}"
            )
        n = int(state["size"])
        for name in ("obs", "next_obs", "actions", "rewards", "dones"):
            getattr(self, name)[:n] = state[name].numpy()
        # (checkpoints from before n-step returns hold one-step transitions only)
        self.steps[:n] = state["steps"].numpy() if "steps" in state else 1.0
        self.size, self.pos = n, int(state["pos"])


class SumTree:
    """A binary sum tree over ``capacity`` non-negative leaves in one float64 array.

    Node 1 is the root, node i has children 2i and 2i + 1, leaf j is node ``leaves + j`` with
    ``leaves`` the capacity rounded up to a power of two (the extra leaves stay 0). Every inner
    node is recomputed from its two children whenever a leaf below it changes (never updated by
    differences), so a tree is a function of its leaves alone: one rebuilt from saved leaves
    equals the original bit for bit.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.leaves = 1 << max(0, (self.capacity - 1).bit_length())
        self.depth = self.leaves.bit_length() - 1  # levels below the root
        self.nodes = np.zeros(2 * self.leaves, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.nodes[1])

    def values(self, idx: np.ndarray | slice) -> np.ndarray:
        """The leaves at ``idx``."""
        return self.nodes[self.leaves :][idx]

    def set(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Set leaves ``idx`` (with repeats the last value wins) and the sums above them."""
        node = np.asarray(idx, dtype=np.int64) + self.leaves
        self.nodes[node] = values
        for _ in range(self.depth):  # one level per step, all changed nodes at once
            node = np.unique(node >> 1)
            self.nodes[node] = self.nodes[2 * node] + self.nodes[2 * node + 1]

    def rebuild(self) -> None:
        """Every inner node from the leaves, level by level (bottom up)."""
        width = self.leaves
        while width > 1:
            width //= 2
            level = np.arange(width, 2 * width)
            self.nodes[level] = self.nodes[2 * level] + self.nodes[2 * level + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """For each value in [0, total), the leaf whose cumulative-sum interval holds it: one
        descent from the root for the whole vector. A step never enters an empty subtree (so a
        value that rounding left at or past the total still lands on a leaf with mass > 0)."""
        mass = np.array(mass, dtype=np.float64)
        node = np.ones(mass.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = 2 * node
            left_sum = self.nodes[left]
            right = (mass >= left_sum) & (self.nodes[left + 1] > 0.0)
            mass = np.where(right, mass - left_sum, mass)
            node = left + right
        return node - self.leaves


class PrioritizedSample(NamedTuple):
    """A prioritized mini-batch: the transitions, where they are, their IS weights."""

    batch: ReplayBatch
    indices: np.ndarray  # (B,) int64 positions in the memory (for :meth:`update_priorities`)
    weights: Tensor  # (B,) float32 importance-sampling weights, max 1


class PrioritizedReplayMemory(ReplayMemory):
    """:class:`ReplayMemory` with proportional prioritized sampling (Schaul et al. 2016).

    ``alpha`` is the priority exponent (0: uniform), ``eps`` the constant added to |TD error| so
    that no transition's probability falls to 0. Priorities are kept as p (the largest one seen
    is a new transition's), the tree holds p^alpha.
    """

    def __init__(self, capacity: int, obs_dim: int, alpha: float, eps: float) -> None:
        super().__init__(capacity, obs_dim)
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.tree = SumTree(self.capacity)
        self.max_priority = 1.0

    def add(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        steps: int = 1,
    ) -> None:
        """Store a transition at the largest priority so far (it overwrites the oldest's)."""
        i = self.pos
        super().add(obs, action, reward, next_obs, terminated, steps)
        self.tree.set(np.array([i]), np.array([self.max_priority**self.alpha]))

    def probabilities(self, idx: np.ndarray) -> np.ndarray:
        """P(i) = p_i^alpha / sum_k p_k^alpha of the transitions at ``idx``."""
        return self.tree.values(idx) / self.tree.total

    def sample_prioritized(
        self, batch_size: int, rng: np.random.Generator, beta: float
    ) -> PrioritizedSample:
        """``batch_size`` transitions drawn with probability P(i), one from each of as many
        equal segments of the total priority (stratified, Schaul et al. Sec. 3.3), with their
        importance-sampling weights (N P(i))^-beta / max_batch (N P(j))^-beta."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay memory")
        total = self.tree.total
        mass = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        idx = self.tree.find(np.minimum(mass, np.nextafter(total, 0.0)))
        weights = (self.size * self.probabilities(idx)) ** (-float(beta))
        weights /= weights.max()
        return PrioritizedSample(self.batch(idx), idx, torch.tensor(weights, dtype=torch.float32))

    def update_priorities(self, idx: np.ndarray, td_errors: np.ndarray) -> None:
        """p_i = |delta_i| + eps for the transitions just learned from (Alg. 1, line 12)."""
        p = np.abs(np.asarray(td_errors, dtype=np.float64)) + self.eps
        self.max_priority = max(self.max_priority, float(p.max()))
        self.tree.set(idx, p**self.alpha)

    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "priorities": torch.from_numpy(self.tree.values(slice(0, self.size)).copy()),
            "max_priority": self.max_priority,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "priorities" not in state:
            raise ValueError("the checkpoint's replay memory has no priorities (not prioritized)")
        super().load_state_dict(state)
        self.tree.nodes[:] = 0.0
        self.tree.nodes[self.tree.leaves : self.tree.leaves + self.size] = state[
            "priorities"
        ].numpy()
        self.tree.rebuild()
        self.max_priority = float(state["max_priority"])
