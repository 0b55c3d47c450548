"""The (K-)DQN learner (paper, Sec. III-A and III-C): replay memory, Q-network, target network.

One learner for both algorithms; only the Q-network differs (:func:`make_q_network`):
``kdqn`` uses the KAN of :mod:`kdqn_sumo.learning.kan`, ``dqn`` the paper's MLP baseline of the same
layer widths. The update is the TD target of eq. (2),

    y = r_t + gamma * (1 - done) * max_a' Q(s_{t+1}, a'; theta'),

with theta' the target network (a hard copy of the Q-network every C environment steps), and
the squared loss of eq. (3) (or its Huber variant) plus, for the KAN, R(theta) of eq. (8).
``n_step`` > 1 (an option beside the paper, off in every preset) replaces eq. (2) by the n-step
target y = sum_{i<k} gamma^i r_{t+i} + gamma^k (1 - done) max_a' Q(s_{t+k}, a'; theta'), k = n
(or what is left of the episode): a lane change that pays off many decisions later is credited
in fewer backups (Sutton and Barto, Sec. 7.1).
Three more options of the DQN family, each off by default and in every preset: ``double``
(Double DQN, van Hasselt, Guez and Silver 2016: the bootstrap is Q(s', argmax_a' Q(s', a';
theta); theta'), the Q-network choosing and the target network valuing, which removes max's
overestimation; with n-step returns the same at s_{t+k}, discounted by gamma^k), ``dueling``
(Wang et al. 2016: Q = V + A - mean(A), :mod:`kdqn_sumo.learning.heads`) and ``prioritized``
(proportional prioritized replay, Schaul et al. 2016, :mod:`kdqn_sumo.learning.replay`: the
per-sample loss weighted by the importance-sampling weights, beta annealed linearly from
``per_beta_start`` to 1 over ``per_beta_steps``, the priorities of a mini-batch set to its
|TD errors| + ``per_eps`` after the step).
Exploration is epsilon-greedy, epsilon decaying linearly from 0.9 to 0.1 (Sec. III-A; presets may
change the floor).

Works with any gymnasium environment with a Box observation and a Discrete action space. All
randomness goes through one seeded ``numpy.random.Generator`` (exploration, replay sampling) and
a ``torch.Generator`` (network initialisation), so a seed fixes a run.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import io
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_bytes
from kdqn_sumo.learning.heads import DuelingHead
from kdqn_sumo.learning.kan import KAN, KanConfig
from kdqn_sumo.learning.replay import (  # re-exported: the replay memories lived here
    PrioritizedReplayMemory,
    ReplayBatch,
    ReplayMemory,
)
from kdqn_sumo.world.metrics import EpisodeRecorder

# kdqn: the KAN Q-network; dqn: the MLP of the same layer widths (the paper's baseline);
# dqn-wide: an MLP of the same depth widened to about the KAN's parameter count (a fair baseline
# for capacity: 35-64-5 is 2,629 parameters as an MLP and 25,669 as the paper's KAN).
ALGOS: tuple[str, ...] = ("kdqn", "dqn", "dqn-wide")
CHECKPOINT_FORMAT = "kdqn_sumo.checkpoint/1"
_SEED_BITS = 30  # training episode seeds lie in [0, 2^30), held-out ones in [2^30, 2^31)


@dataclass(frozen=True)
class LearnerConfig:
    """Hyper-parameters of the (K-)DQN learner. Steps are environment (policy) steps."""

    hidden: tuple[int, ...] = (64,)  # widths of the hidden layers, KAN and MLP alike
    gamma: float = 0.99  # discount factor of eq. (2)
    lr: float = 5e-4  # Adam step size
    batch_size: int = 64  # [transitions] per gradient step
    buffer_size: int = 50_000  # [transitions] replay memory capacity
    learning_starts: int = 1_000  # [steps] before the first gradient step
    train_freq: int = 1  # [steps] between updates
    gradient_steps: int = 1  # gradient steps per update
    target_update_interval: int = 500  # C [steps] between hard target-network syncs
    eps_start: float = 0.9  # epsilon at step 0 (paper, Sec. III-A)
    eps_end: float = 0.1  # epsilon after the decay (paper, Sec. III-A)
    eps_decay_steps: int = 20_000  # [steps] of the linear decay from eps_start to eps_end
    n_step: int = 1  # [steps] summed in the TD target before it bootstraps (1: eq. 2)
    huber: bool = True  # Huber (smooth L1) instead of the squared loss of eq. (3)
    double: bool = False  # Double DQN: Q-network picks argmax_a' Q(s', a'), target net values it
    dueling: bool = False  # dueling head Q = V + A - mean(A): one more output, V (heads.py)
    prioritized: bool = False  # proportional prioritized replay (replay.py), not uniform
    per_alpha: float = 0.6  # priority exponent: P(i) ~ p_i^alpha (0: uniform)
    per_beta_start: float = 0.4  # importance-sampling exponent at step 0, linearly to 1
    per_beta_steps: int = 20_000  # [steps] of beta's anneal to 1 (as eps_decay_steps)
    per_eps: float = 1e-6  # [|TD error|] added to a priority, so that none is 0
    max_grad_norm: float | None = 10.0  # gradient-norm clip (None: no clipping)
    kan: KanConfig = field(default_factory=KanConfig)  # the KAN of algo "kdqn"

    def __post_init__(self) -> None:
        if not self.hidden or any(int(w) < 1 for w in self.hidden):
            raise ValueError(f"hidden widths must be >= 1, got {self.hidden}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        for name in ("batch_size", "buffer_size", "train_freq", "gradient_steps", "n_step"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.target_update_interval < 1:
            raise ValueError("target_update_interval must be >= 1")
        if self.learning_starts < 0 or self.eps_decay_steps < 0:
            raise ValueError("learning_starts and eps_decay_steps must be >= 0")
        if not (0.0 <= self.eps_end <= 1.0 and 0.0 <= self.eps_start <= 1.0):
            raise ValueError("eps_start and eps_end must be in [0, 1]")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ValueError("max_grad_norm must be > 0 or None")
        if not isinstance(self.kan, KanConfig):
            raise ValueError("kan must be a KanConfig")
        if self.per_alpha < 0 or not 0.0 <= self.per_beta_start <= 1.0:
            raise ValueError("per_alpha must be >= 0 and per_beta_start in [0, 1]")
        if self.per_beta_steps < 0 or not self.per_eps > 0:
            raise ValueError("per_beta_steps must be >= 0 and per_eps > 0")


# Hyper-parameter presets, per algorithm; the learner code is the same for all of them.
# "paper": the roundabout runs (epsilon 0.9 -> 0.1 as in Sec. III-A).
# "cartpole": CartPole-v1 solved in a few minutes on 2 cores (tests, `train --env CartPole-v1`):
# bursts of 128 gradient steps every 256 steps against a target refreshed between bursts
# (rl-zoo's DQN setting), epsilon down to 0.02 because "solved" is judged on the
# epsilon-greedy training episodes. The two networks want different step sizes there: the MLP
# never leaves the random-policy plateau at 3e-4 or 5e-4 (seeds 0-2), while the KAN, which
# fits the same Q-targets far more closely per step, oscillates at 1e-3 and solves at 3e-4
# (seeds 0-3, 15k-62k steps; the MLP at 1e-3: 57k-74k steps).
_CARTPOLE = LearnerConfig(
    lr=1e-3,
    learning_starts=1_000,
    train_freq=256,
    gradient_steps=128,
    target_update_interval=10,
    eps_decay_steps=8_000,
    eps_end=0.02,
)
# K-DQN on the roundabout: eq. 8 and eq. 9 on and the KAN's own step size, as the factorial of
# studies/kdqn_hparams.toml chose them (results/kdqn_hparams/README.md: step size 1e-3 beat 5e-4,
# lambda_1 / lambda_2 = 1e-5 / 1e-6 beat off and 1e-4 / 1e-5; the group size was a tie, and is 4
# as in the paper). The MLPs keep the defaults.
_KDQN_PAPER = LearnerConfig(lr=1e-3, kan=KanConfig(lambda1=1e-5, lambda2=1e-6, share_group_size=4))
PRESETS: dict[str, dict[str, LearnerConfig]] = {
    "paper": {"kdqn": _KDQN_PAPER, "dqn": LearnerConfig(), "dqn-wide": LearnerConfig()},
    "cartpole": {
        "kdqn": dataclasses.replace(_CARTPOLE, lr=3e-4),
        "dqn": _CARTPOLE,
        "dqn-wide": _CARTPOLE,
    },
}


def preset(name: str, algo: str) -> LearnerConfig:
    """The learner config of preset ``name`` for ``algo``."""
    try:
        return PRESETS[name][algo]
    except KeyError:
        raise ValueError(f"no preset {name!r} for algo {algo!r}") from None


# ------------------------------------------------------------------------------------------------
# Small helpers (SB3 style), tested on their own


def linear_schedule(start: float, end: float, duration: int, t: int) -> float:
    """``start`` at t = 0, linearly to ``end`` at t = duration, ``end`` afterwards."""
    if duration <= 0 or t >= duration:
        return end
    return start + (end - start) * (t / duration)


def td_target(
    rewards: Tensor, dones: Tensor, next_q: Tensor, gamma: float, steps: Tensor | None = None
) -> Tensor:
    """eq. (2): y = r + gamma * (1 - done) * max_a' Q_target(s', a'); ``next_q`` is (B, A).

    With ``steps`` (B,), the number of rewards summed in ``rewards`` (n-step returns), the
    bootstrap is discounted by gamma^steps."""
    discount = gamma if steps is None else torch.pow(gamma, steps)
    return rewards + discount * (1.0 - dones) * next_q.max(dim=1).values


def double_td_target(
    rewards: Tensor,
    dones: Tensor,
    next_q_target: Tensor,
    next_q_online: Tensor,
    gamma: float,
    steps: Tensor | None = None,
) -> Tensor:
    """Double DQN (van Hasselt et al. 2016, eq. 4): y = r + gamma^k (1 - done) *
    Q_target(s', argmax_a' Q_online(s', a')); both (B, A), ``steps`` as in :func:`td_target`."""
    discount = gamma if steps is None else torch.pow(gamma, steps)
    chosen = next_q_online.argmax(dim=1, keepdim=True)
    return rewards + discount * (1.0 - dones) * next_q_target.gather(1, chosen).squeeze(1)


def hard_update(target: nn.Module, source: nn.Module) -> None:
    """theta' <- theta: copy every parameter and buffer of ``source`` into ``target``."""
    with torch.no_grad():
        for t, s in zip(target.state_dict().values(), source.state_dict().values(), strict=True):
            t.copy_(s)


def episode_seed(run_seed: int, episode: int, *, held_out: bool = False) -> int:
    """Environment seed of one episode: well mixed from (run seed, episode index).

    Training episodes get seeds in [0, 2^30), held-out (evaluation) episodes seeds in
    [2^30, 2^31): the two sets are disjoint for every run seed, so a policy is never evaluated
    on a traffic scene it was trained on. Both fit SUMO's 31-bit ``--seed``.
    """
    ss = np.random.SeedSequence([int(run_seed), int(episode), int(held_out)])
    low = int(ss.generate_state(1, dtype=np.uint32)[0]) & ((1 << _SEED_BITS) - 1)
    return low | ((1 << _SEED_BITS) if held_out else 0)


# ------------------------------------------------------------------------------------------------
# Q-networks


class MLP(nn.Sequential):
    """The paper's DQN baseline: a ReLU multi-layer perceptron, e.g. widths (35, 64, 5)."""

    def __init__(self, widths: Sequence[int], *, generator: torch.Generator | None = None) -> None:
        widths = tuple(int(w) for w in widths)
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
            lin = nn.Linear(a, b)
            bound = 1.0 / math.sqrt(a)  # nn.Linear's own init, drawn from our generator
            with torch.no_grad():
                nn.init.kaiming_uniform_(lin.weight, a=math.sqrt(5), generator=generator)
                lin.bias.uniform_(-bound, bound, generator=generator)
            layers.append(lin)
            if i < len(widths) - 2:
                layers.append(nn.ReLU())
        super().__init__(*layers)
        self.widths = widths


def make_q_network(
    algo: str,
    obs_dim: int,
    n_actions: int,
    cfg: LearnerConfig,
    *,
    generator: torch.Generator | None = None,
) -> nn.Module:
    """The Q-network of ``algo``: ``kdqn`` -> KAN, ``dqn`` -> MLP, both obs_dim -> hidden -> A;
    ``dqn-wide`` -> MLP with the hidden widths of :func:`wide_hidden`. With ``cfg.dueling`` the
    network emits A + 1 outputs (V and the advantages) under a :class:`DuelingHead`."""
    out = int(n_actions) + 1 if cfg.dueling else int(n_actions)
    widths = (int(obs_dim), *cfg.hidden, out)
    if algo == "kdqn":
        body: nn.Module = KAN(widths, cfg.kan, generator=generator)
    elif algo == "dqn":
        body = MLP(widths, generator=generator)
    elif algo == "dqn-wide":
        body = MLP((widths[0], *wide_hidden(obs_dim, out, cfg), out), generator=generator)
    else:
        raise ValueError(f"unknown algorithm {algo!r} (expected one of {', '.join(ALGOS)})")
    return DuelingHead(body, n_actions) if cfg.dueling else body


def mlp_parameter_count(widths: Sequence[int]) -> int:
    return sum(a * b + b for a, b in zip(widths[:-1], widths[1:], strict=True))


def wide_hidden(obs_dim: int, n_actions: int, cfg: LearnerConfig) -> tuple[int, ...]:
    """``cfg.hidden`` scaled by one factor so that the MLP has about as many parameters as the
    KAN of ``cfg`` (the closest count over integer widths; 35-64-5 with the paper's KAN gives
    35-626-5, 25,671 parameters against the KAN's 25,669)."""
    kan = KAN(
        (obs_dim, *cfg.hidden, n_actions), cfg.kan, generator=torch.Generator().manual_seed(0)
    )
    target = sum(p.numel() for p in kan.parameters())

    def hidden(k: float) -> tuple[int, ...]:
        return tuple(max(1, round(h * k)) for h in cfg.hidden)

    def count(k: float) -> int:
        return mlp_parameter_count((obs_dim, *hidden(k), n_actions))

    lo, hi = 1.0, 2.0
    while count(hi) < target:
        hi *= 2.0
    for _ in range(60):  # bisection on the factor; the count grows with it
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if count(mid) < target else (lo, mid)
    return min(
        (hidden(lo), hidden(hi)),
        key=lambda h: abs(mlp_parameter_count((obs_dim, *h, n_actions)) - target),
    )


# ------------------------------------------------------------------------------------------------
# Policies and the agent


class Policy(Protocol):
    """What an episode runner needs from a policy."""

    def act(self, obs: np.ndarray) -> int: ...

    def q_values(self, obs: np.ndarray) -> np.ndarray: ...

    def select_action(self, q: np.ndarray) -> int: ...


def _obs_tensor(obs: np.ndarray) -> Tensor:
    return torch.tensor(np.asarray(obs, dtype=np.float32).reshape(1, -1))  # (1, obs_dim)


class GreedyPolicy:
    """argmax_a Q(s, a) of a trained Q-network (evaluation, ``run --policy CHECKPOINT``)."""

    def __init__(
        self, q_net: nn.Module, n_actions: int, info: dict[str, Any] | None = None
    ) -> None:
        self.q_net = q_net.eval()
        self.n_actions = int(n_actions)
        self.info: dict[str, Any] = dict(info or {})  # algo, env id, ... of its checkpoint
        self.algo: str = str(self.info.get("algo", "checkpoint"))

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.q_net(_obs_tensor(obs))[0].numpy()  # (A,)

    def select_action(self, q: np.ndarray) -> int:
        return int(np.argmax(q))

    def act(self, obs: np.ndarray) -> int:
        return self.select_action(self.q_values(obs))


class DQNAgent:
    """DQN with a pluggable Q-network (``kdqn`` or ``dqn``); everything else is shared.

    ``act``/``select_action`` are epsilon-greedy during training (``greedy=True`` for the greedy
    action); ``observe`` stores a transition and runs the updates that are due.
    """

    def __init__(
        self, obs_dim: int, n_actions: int, algo: str, cfg: LearnerConfig, seed: int
    ) -> None:
        if algo not in ALGOS:
            raise ValueError(f"unknown algorithm {algo!r} (expected one of {', '.join(ALGOS)})")
        self.algo = algo
        self.cfg = cfg
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        self.rng = np.random.default_rng(seed)  # exploration and replay sampling
        gen = torch.Generator().manual_seed(int(seed))  # network initialisation
        self.q_net = make_q_network(algo, obs_dim, n_actions, cfg, generator=gen)
        self.target_net = make_q_network(algo, obs_dim, n_actions, cfg, generator=gen)
        hard_update(self.target_net, self.q_net)
        self.target_net.requires_grad_(False)
        self._params = [p for p in self.q_net.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(self._params, lr=cfg.lr, fused=True)
        self.replay: ReplayMemory = (
            PrioritizedReplayMemory(cfg.buffer_size, obs_dim, cfg.per_alpha, cfg.per_eps)
            if cfg.prioritized
            else ReplayMemory(cfg.buffer_size, obs_dim)
        )
        self._regularized = bool(getattr(self.q_net, "has_regularization", False))
        # R(theta) of eq. 8 through autograd instead of its closed-form gradient (the tests'
        # reference: the same numbers bit for bit, a slower step)
        self._autograd_regularization = False
        self.env_steps = 0  # transitions observed
        self.grad_steps = 0  # gradient steps taken
        self.episodes_done = 0
        self._last_loss: Tensor | None = None
        self.last_td_errors = torch.zeros(0)  # y - Q(s, a) of the last weighted step (PER)
        # n-step returns: the episode's last n - 1 (obs, action, reward), not yet stored
        self._window: collections.deque[tuple[np.ndarray, int, float]] = collections.deque()

    # -- acting ---------------------------------------------------------------------------------

    @property
    def epsilon(self) -> float:
        c = self.cfg
        return linear_schedule(c.eps_start, c.eps_end, c.eps_decay_steps, self.env_steps)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q(s, .) of the Q-network, shape (n_actions,)."""
        with torch.no_grad():
            return self.q_net(_obs_tensor(obs))[0].numpy()

    def select_action(self, q: np.ndarray, greedy: bool = False) -> int:
        """epsilon-greedy on given Q-values; draws from the agent's generator exactly as ``act``."""
        if not greedy and self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        return int(np.argmax(q))

    def act(self, obs: np.ndarray, greedy: bool = False) -> int:
        """epsilon-greedy action; the Q-network is only evaluated for a greedy choice."""
        if not greedy and self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        return int(np.argmax(self.q_values(obs)))

    # -- learning -------------------------------------------------------------------------------

    def observe(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool = False,
    ) -> None:
        """Store (s, a, r, s', done) and run the gradient steps and target sync that are due.

        With ``n_step`` > 1 the transition stored is the one that starts n - 1 steps earlier
        (its n rewards summed, discounted); ``terminated`` or ``truncated`` ends the episode and
        stores the shorter ones that remain (bootstrapping from ``next_obs`` unless terminated).
        """
        c = self.cfg
        next_obs = np.asarray(next_obs).reshape(-1)
        if c.n_step == 1:
            self.replay.add(np.asarray(obs).reshape(-1), action, reward, next_obs, terminated)
        else:
            self._window.append((np.asarray(obs).reshape(-1), action, reward))
            if len(self._window) == c.n_step:
                self._store_window(next_obs, terminated)
            if terminated or truncated:
                while self._window:
                    self._store_window(next_obs, terminated)
        self.env_steps += 1
        if self.env_steps >= c.learning_starts and self.env_steps % c.train_freq == 0:
            for _ in range(c.gradient_steps):
                self.update()
        if self.env_steps % c.target_update_interval == 0:
            hard_update(self.target_net, self.q_net)

    def _store_window(self, next_obs: np.ndarray, terminated: bool) -> None:
        """Store the oldest transition of the window with the discounted sum of its rewards."""
        ret = 0.0
        for _, _, r in reversed(self._window):
            ret = r + self.cfg.gamma * ret
        obs, action, _ = self._window.popleft()
        self.replay.add(obs, action, ret, next_obs, terminated, steps=len(self._window) + 1)

    @property
    def per_beta(self) -> float:
        """The importance-sampling exponent of prioritized replay at this step."""
        c = self.cfg
        return linear_schedule(c.per_beta_start, 1.0, c.per_beta_steps, self.env_steps)

    def update(self) -> None:
        """One gradient step on a sampled mini-batch: uniform, or prioritized (then the
        mini-batch's priorities are set to its new |TD errors|)."""
        if not isinstance(self.replay, PrioritizedReplayMemory):
            self.gradient_step(self.replay.sample(self.cfg.batch_size, self.rng))
            return
        sample = self.replay.sample_prioritized(self.cfg.batch_size, self.rng, self.per_beta)
        self.gradient_step(sample.batch, sample.weights)
        self.replay.update_priorities(sample.indices, self.last_td_errors.numpy())

    def gradient_step(self, batch: ReplayBatch, weights: Tensor | None = None) -> Tensor:
        """TD target (eq. 2; Double DQN's with ``double``), loss (eq. 3, + R(theta) of eq. 8
        for the KAN), Adam; the loss. ``weights`` (B,), prioritized replay's importance-sampling
        weights, multiply the per-sample losses before their mean; the TD errors y - Q(s, a)
        are then kept in ``last_td_errors``."""
        steps = None if self.cfg.n_step == 1 else batch.steps
        with torch.no_grad():
            next_q = self.target_net(batch.next_obs)
            if self.cfg.double:
                online = self.q_net(batch.next_obs)
                y = double_td_target(
                    batch.rewards, batch.dones, next_q, online, self.cfg.gamma, steps
                )
            else:
                y = td_target(batch.rewards, batch.dones, next_q, self.cfg.gamma, steps)
        q = self.q_net(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)  # (B,)
        if weights is None:
            loss = F.smooth_l1_loss(q, y) if self.cfg.huber else F.mse_loss(q, y)
        else:
            per = F.smooth_l1_loss if self.cfg.huber else F.mse_loss
            loss = (weights * per(q, y, reduction="none")).mean()
            self.last_td_errors = (y - q).detach()
        for p in self._params:  # optimizer.zero_grad(set_to_none=True), without its profiler scope
            p.grad = None
        if not self._regularized:
            loss.backward()
        elif self._autograd_regularization:  # the reference: R(theta) through autograd
            loss = loss + self.q_net.regularization()
            loss.backward()
        else:  # the same gradient and loss, bit for bit, from R's closed-form gradient
            loss.backward()
            loss = loss.detach() + self.q_net.add_regularization_grad_()
        if self.cfg.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self._params, self.cfg.max_grad_norm, foreach=True)
        self.optimizer.step()
        self.grad_steps += 1
        self._last_loss = loss.detach()
        return self._last_loss

    @property
    def last_loss(self) -> float | None:
        """Loss of the last gradient step (None before the first)."""
        return None if self._last_loss is None else float(self._last_loss)

    # -- state ----------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs: networks, optimizer, replay, counters, RNG states."""
        return {
            "algo": self.algo,
            "q_net": self.q_net.state_dict(),
            "target_net": self.target_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "replay": self.replay.state_dict(),
            "env_steps": self.env_steps,
            "grad_steps": self.grad_steps,
            "episodes_done": self.episodes_done,
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["algo"] != self.algo:
            raise ValueError(f"state is for algo {state['algo']!r}, agent is {self.algo!r}")
        self.q_net.load_state_dict(state["q_net"])
        self.target_net.load_state_dict(state["target_net"])
        # deep copy: Optimizer.load_state_dict keeps the given state tensors, which would
        # otherwise be shared with (and updated twice by) the agent the state came from
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
        self.replay.load_state_dict(state["replay"])
        self.env_steps = int(state["env_steps"])
        self.grad_steps = int(state["grad_steps"])
        self.episodes_done = int(state["episodes_done"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])


# ------------------------------------------------------------------------------------------------
# Episodes


def run_episode(
    env: gym.Env,
    policy: Policy,
    *,
    seed: int,
    recorder: EpisodeRecorder,
    learner: DQNAgent | None = None,
) -> dict[str, Any]:
    """Play one episode from ``env.reset(seed=seed)``; return the recorder's CSV row.

    If the environment offers ``set_action_preferences`` (the roundabout's action inspector,
    which orders its priority list by them), it gets the Q-values before every step. With a
    ``learner``, each transition is passed to ``learner.observe`` with the action that was
    executed (``info["action_executed"]``: the action inspector's replacement, or the meta-action
    of a decision spent in IDM following), not the one the policy proposed: the replay memory
    holds what happened.
    """
    prefs = getattr(env.unwrapped, "set_action_preferences", None)
    obs, info = env.reset(seed=int(seed))
    recorder.start(info)
    while True:
        if prefs is not None:
            q = policy.q_values(obs)
            prefs(q)
            action = policy.select_action(q)
        else:
            action = policy.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        recorder.step(float(reward), bool(terminated), bool(truncated), info)
        if learner is not None:
            executed = int(info.get("action_executed", action))
            learner.observe(
                obs, executed, float(reward), next_obs, bool(terminated), bool(truncated)
            )
        if terminated or truncated:
            return recorder.row()
        obs = next_obs


def train_episodes(
    env: gym.Env,
    agent: DQNAgent,
    *,
    episodes: int,
    run_seed: int,
    mode: str,
    start_episode: int = 0,
) -> Iterator[dict[str, Any]]:
    """The training loop: episodes ``start_episode .. episodes - 1``, one CSV row each.

    Episode ``e`` is seeded with :func:`episode_seed` (run_seed, e), so a run resumed at an
    episode boundary from a checkpoint replays exactly the episodes of an uninterrupted run.
    """
    for e in range(start_episode, episodes):
        rec = EpisodeRecorder(algo=agent.algo, mode=mode, seed=run_seed, episode=e, phase="train")
        row = run_episode(env, agent, seed=episode_seed(run_seed, e), recorder=rec, learner=agent)
        agent.episodes_done = e + 1
        yield row


# ------------------------------------------------------------------------------------------------
# Checkpoints


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` (plus the format tag) atomically: a crash never leaves half a file."""
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, **payload}, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


# What a greedy policy needs of a checkpoint's agent state: the Q-network (DQN family) or the
# actor-critic network (ppo, a2c, acktr); the rest (target network, optimizer, replay memory or
# rollout buffer, RNG states, training rows) only serves ``train --resume``.
POLICY_STATE = ("algo", "q_net", "policy")


def export_policy(checkpoint: Path, path: Path) -> None:
    """Write the greedy policy of ``checkpoint`` to ``path``: a checkpoint without what only a
    resumed run needs, loaded by ``eval --checkpoint`` and ``run --policy`` like the full one
    (a K-DQN policy is about 0.2 MB against 10 MB with its replay memory)."""
    ckpt = load_checkpoint(checkpoint)
    agent = {k: v for k, v in ckpt["agent"].items() if k in POLICY_STATE}
    keep = {k: v for k, v in ckpt.items() if k not in ("agent", "rows", "format")}
    save_checkpoint(path, {**keep, "agent": agent})


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` (tensors and plain data only).

    Raises:
        UserError: the file is missing, truncated, corrupt, or not a kdqn_sumo checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no checkpoint at {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds on a damaged zip/pickle
        raise UserError(
            f"cannot read checkpoint {path}: truncated or corrupt file ({type(exc).__name__})"
        ) from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"{path} is not a kdqn_sumo checkpoint")
    return data
