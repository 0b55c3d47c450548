"""The replay memory of the DQN family: the uniform ring buffer of the paper's DQN (Sec. III-A).

All randomness comes from the generator passed in (the agent's seeded one), so a seed fixes the
draws; checkpoints hold the stored transitions, and a restored memory draws what the original
would.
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
