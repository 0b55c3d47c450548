"""The paper's benchmark algorithms (Sec. VI): PPO, A2C and ACKTR on the same env, CSV and seeds.

PPO and A2C are Stable-Baselines3's: its actor-critic MLP policy, its rollout buffer with GAE
and its ``train()`` update, unchanged. ACKTR is not in SB3 or sb3-contrib; :class:`ACKTR` is
SB3's A2C whose optimizer is the K-FAC natural gradient with the ACKTR trust region of
:mod:`kdqn_sumo.learning.kfac` (Wu et al. 2017), fed by a sampled-Fisher pass before each update.

The rollouts are collected here, not by SB3's ``learn()`` (:class:`OnPolicyAgent`), in the
same way as SB3's ``collect_rollouts`` with one environment (a time-limit truncation
bootstraps from V(s')), because the comparison with K-DQN needs three things that ``learn()``
does not give: episode ``e`` is reset with ``learner.episode_seed(seed, e)`` so every algorithm
sees the same traffic; a run is exactly N episodes; and a checkpoint at any episode boundary
(the partly filled rollout buffer included) resumes bit for bit. On the roundabout the policy's
action probabilities are passed to the action inspector as its preferences (as K-DQN passes its
Q-values).

Randomness: SB3 samples actions from torch's global generator and shuffles mini-batches with
numpy's global one; both are seeded from the run seed and saved in every checkpoint.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import Tensor, nn

from kdqn_sumo.learning.kfac import KFAC
from kdqn_sumo.learning.learner import episode_seed
from kdqn_sumo.world.metrics import EpisodeRecorder

ALGOS: tuple[str, ...] = ("ppo", "a2c", "acktr")

# ------------------------------------------------------------------------------------------------
# Configs. Steps are environment (policy) steps: 1 s of simulated time on the roundabout.


@dataclass(frozen=True)
class PPOConfig:
    """PPO (Schulman et al. 2017), SB3's implementation. Defaults: SB3's, except n_steps and
    ent_coef (see :data:`PRESETS`)."""

    hidden: tuple[int, ...] = (64, 64)  # widths of the policy MLP and of the separate value MLP
    lr: float = 3e-4  # Adam step size (constant)
    n_steps: int = 512  # [steps] per rollout (SB3: 2048)
    batch_size: int = 64  # [transitions] per mini-batch
    n_epochs: int = 10  # passes over each rollout
    gamma: float = 0.99  # discount factor (as K-DQN)
    gae_lambda: float = 0.95  # GAE lambda
    clip_range: float = 0.2  # epsilon of the clipped surrogate objective
    ent_coef: float = 0.01  # entropy bonus (SB3: 0)
    vf_coef: float = 0.5  # value-loss weight
    max_grad_norm: float = 0.5  # gradient-norm clip
    normalize_advantage: bool = True  # per mini-batch

    def __post_init__(self) -> None:
        _check_common(self)
        if self.batch_size < 1 or self.n_epochs < 1:
            raise ValueError("batch_size and n_epochs must be >= 1")
        if not self.clip_range > 0:
            raise ValueError(f"clip_range must be > 0, got {self.clip_range}")


@dataclass(frozen=True)
class A2CConfig:
    """A2C (Mnih et al. 2016), SB3's implementation (RMSprop). Defaults: SB3's, except n_steps
    and ent_coef (see :data:`PRESETS`)."""

    hidden: tuple[int, ...] = (64, 64)  # widths of the policy MLP and of the separate value MLP
    lr: float = 7e-4  # RMSprop step size (constant)
    n_steps: int = 32  # [steps] per update (SB3: 5, meant for 16 parallel envs)
    gamma: float = 0.99  # discount factor (as K-DQN)
    gae_lambda: float = 1.0  # 1: n-step returns, as the original A2C
    ent_coef: float = 0.01  # entropy bonus (SB3: 0)
    vf_coef: float = 0.5  # value-loss weight
    max_grad_norm: float = 0.5  # gradient-norm clip
    normalize_advantage: bool = False
    rms_prop_eps: float = 1e-5  # RMSprop epsilon (SB3, from the original A2C)

    def __post_init__(self) -> None:
        _check_common(self)
        if not self.rms_prop_eps > 0:
            raise ValueError("rms_prop_eps must be > 0")


@dataclass(frozen=True)
class ACKTRConfig:
    """ACKTR (Wu et al. 2017): A2C with a K-FAC natural-gradient step in a KL trust region.
    Optimizer defaults from the ACKTR reference implementation (OpenAI baselines)."""

    hidden: tuple[int, ...] = (64, 64)  # widths of the policy MLP and of the separate value MLP
    lr: float = 0.25  # eta_max, the largest step size (the KL clip usually sets a smaller one)
    n_steps: int = 32  # [steps] per update (baselines: 20 x 32 envs)
    gamma: float = 0.99  # discount factor (as K-DQN)
    gae_lambda: float = 1.0  # 1: n-step returns, as ACKTR
    ent_coef: float = 0.01  # entropy bonus (baselines: 0.01)
    vf_coef: float = 0.5  # value-loss weight (baselines: 0.5)
    max_grad_norm: float = 0.5  # clip of the plain gradient before preconditioning
    normalize_advantage: bool = False
    kl_clip: float = 1e-3  # delta: 0.5 step^T F step <= delta (= baselines' kfac_clip 2e-3)
    damping: float = 1e-2  # lambda of (A (x) G + lambda I)^-1 (baselines: 1e-2)
    momentum: float = 0.9  # momentum of the preconditioned step, step size lr (1 - momentum)
    stat_decay: float = 0.99  # running-average decay of the Kronecker factors, per update

    def __post_init__(self) -> None:
        _check_common(self)
        if not (self.kl_clip > 0 and self.damping > 0):
            raise ValueError("kl_clip and damping must be > 0")
        if not (0.0 <= self.momentum < 1.0 and 0.0 <= self.stat_decay < 1.0):
            raise ValueError("momentum and stat_decay must be in [0, 1)")


BaselineConfig = PPOConfig | A2CConfig | ACKTRConfig
CONFIGS: dict[str, type] = {"ppo": PPOConfig, "a2c": A2CConfig, "acktr": ACKTRConfig}


def _check_common(cfg: Any) -> None:
    if not cfg.hidden or any(int(w) < 1 for w in cfg.hidden):
        raise ValueError(f"hidden widths must be >= 1, got {cfg.hidden}")
    if cfg.n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {cfg.n_steps}")
    if not 0.0 <= cfg.gamma <= 1.0 or not 0.0 <= cfg.gae_lambda <= 1.0:
        raise ValueError("gamma and gae_lambda must be in [0, 1]")
    if not cfg.lr > 0 or not cfg.max_grad_norm > 0:
        raise ValueError("lr and max_grad_norm must be > 0")
    if cfg.ent_coef < 0 or cfg.vf_coef < 0:
        raise ValueError("ent_coef and vf_coef must be >= 0")


# Presets, named as the DQN learner's (learner.PRESETS).
# "paper": the roundabout. The paper gives no hyper-parameters for its benchmarks, so these are
# the libraries' defaults, adapted to one environment acting at 1 Hz with 30-60-step episodes:
# PPO updates every 512 steps (~10-15 episodes, not SB3's 2048, which would be only ~16 updates
# in an 800-episode run); A2C and ACKTR every 32 steps (about one episode); a small entropy
# bonus (0.01, ACKTR's) for all three, so that the three share everything but the update rule.
# "cartpole": rl-zoo's tuned CartPole-v1 settings with their 8 parallel envs folded into one
# env's rollout length (rl-zoo's linear schedules held constant), used by the tests.
PRESETS: dict[str, dict[str, BaselineConfig]] = {
    "paper": {"ppo": PPOConfig(), "a2c": A2CConfig(), "acktr": ACKTRConfig()},
    "cartpole": {
        "ppo": PPOConfig(
            lr=1e-3, n_steps=256, batch_size=256, n_epochs=20, gamma=0.98, gae_lambda=0.8,
            ent_coef=0.0,
        ),
        "a2c": A2CConfig(n_steps=8, ent_coef=0.0),
        "acktr": ACKTRConfig(n_steps=32, ent_coef=0.0),
    },
}  # fmt: skip


def preset(name: str, algo: str) -> BaselineConfig:
    """The config of preset ``name`` for ``algo``."""
    try:
        return PRESETS[name][algo]
    except KeyError:
        raise ValueError(f"no preset {name!r} for algo {algo!r}") from None


# ------------------------------------------------------------------------------------------------
# ACKTR = SB3's A2C + K-FAC


class ACKTR(A2C):
    """A2C whose update is one K-FAC natural-gradient step inside the ACKTR KL trust region.

    Before each update a *Fisher pass* records the Kronecker factors of every Linear layer:
    the log-likelihood of actions sampled from the current policy (so that its gradient
    statistics are those of the policy's Fisher matrix, not of the advantage-weighted loss),
    plus, for the value network, the Gauss-Newton matrix of ``vf_coef * (V - R)^2``
    (per-sample output gradients ``sqrt(2 vf_coef) * eps``, eps ~ N(0, 1)). Then A2C's loss
    is back-propagated, its gradient norm clipped, and :class:`~kdqn_sumo.learning.kfac.KFAC` steps.
    """

    def __init__(
        self,
        *args: Any,
        kl_clip: float = 1e-3,
        damping: float = 1e-2,
        momentum: float = 0.9,
        stat_decay: float = 0.99,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, use_rms_prop=False, **kwargs)
        self.policy.optimizer = KFAC(
            self.policy,
            lr=self.lr_schedule(1.0),
            momentum=momentum,
            damping=damping,
            kl_clip=kl_clip,
            stat_decay=stat_decay,
        )

    def train(self) -> None:
        """One ACKTR update on the rollout buffer (SB3's ``A2C.train`` plus the Fisher pass)."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        opt: KFAC = self.policy.optimizer  # type: ignore[assignment]
        for data in self.rollout_buffer.get(batch_size=None):  # the whole rollout, once
            obs, actions = data.observations, data.actions.long().flatten()
            # Fisher pass: log pi of freshly sampled actions; Gauss-Newton of the value loss.
            with opt.record_statistics():
                _, values_f, log_prob_f = self.policy(obs)  # samples a ~ pi(.|s)
                noise = torch.randn_like(values_f)  # (B, 1)
                value_fisher = math.sqrt(2.0 * self.vf_coef) * (values_f * noise).mean()
                opt.zero_grad()
                (-log_prob_f.mean() + value_fisher).backward()
            # A2C's loss and gradient
            values, log_prob, entropy = self.policy.evaluate_actions(obs, actions)
            values = values.flatten()
            advantages = data.advantages
            if self.normalize_advantage:
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
            policy_loss = -(advantages * log_prob).mean()
            value_loss = F.mse_loss(data.returns, values)
            entropy_loss = -torch.mean(entropy)
            loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            opt.step()
        self._n_updates += 1
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/policy_loss", policy_loss.item())
        self.logger.record("train/value_loss", value_loss.item())
        self.logger.record("train/kl_step_scale", float(opt.last_scale or 0.0))


# ------------------------------------------------------------------------------------------------
# The agent


class _SpacesOnly(gym.Env):
    """An env that only has spaces: SB3 builds its networks and buffer from an env, while the
    real environment is stepped by :func:`train_episodes`."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        raise RuntimeError("_SpacesOnly only carries spaces: it is never reset or stepped")

    def step(self, action: Any):
        raise RuntimeError("_SpacesOnly only carries spaces: it is never reset or stepped")


def _policy_kwargs(cfg: BaselineConfig) -> dict[str, Any]:
    """SB3 MlpPolicy: separate tanh MLPs for the policy and the value (SB3's default layout)."""
    hidden = [int(w) for w in cfg.hidden]
    return {"net_arch": {"pi": hidden, "vf": hidden}, "activation_fn": nn.Tanh}


def _spaces(obs_dim: int, n_actions: int) -> tuple[spaces.Box, spaces.Discrete]:
    box = spaces.Box(-np.inf, np.inf, shape=(int(obs_dim),), dtype=np.float32)
    return box, spaces.Discrete(int(n_actions))


def make_model(
    algo: str, obs_dim: int, n_actions: int, cfg: BaselineConfig, seed: int
) -> OnPolicyAlgorithm:
    """The SB3 algorithm object of ``algo`` (seeds torch's and numpy's global generators)."""
    obs_space, act_space = _spaces(obs_dim, n_actions)
    common = {
        "policy": "MlpPolicy",
        "env": _SpacesOnly(obs_space, act_space),
        "learning_rate": cfg.lr,
        "n_steps": cfg.n_steps,
        "gamma": cfg.gamma,
        "gae_lambda": cfg.gae_lambda,
        "ent_coef": cfg.ent_coef,
        "vf_coef": cfg.vf_coef,
        "max_grad_norm": cfg.max_grad_norm,
        "normalize_advantage": cfg.normalize_advantage,
        "policy_kwargs": _policy_kwargs(cfg),
        "seed": int(seed),
        "device": "cpu",
        "verbose": 0,
    }
    if algo == "ppo" and isinstance(cfg, PPOConfig):
        model = PPO(
            **common, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, clip_range=cfg.clip_range
        )
    elif algo == "a2c" and isinstance(cfg, A2CConfig):
        model = A2C(**common, rms_prop_eps=cfg.rms_prop_eps)
    elif algo == "acktr" and isinstance(cfg, ACKTRConfig):
        model = ACKTR(
            **common,
            kl_clip=cfg.kl_clip,
            damping=cfg.damping,
            momentum=cfg.momentum,
            stat_decay=cfg.stat_decay,
        )
    else:
        raise ValueError(f"no model for algo {algo!r} with {type(cfg).__name__}")
    model.set_logger(Logger(folder=None, output_formats=[]))  # train() logs; we keep nothing
    return model


def _obs_tensor(obs: np.ndarray) -> Tensor:
    return torch.tensor(np.asarray(obs, dtype=np.float32).reshape(1, -1))  # (1, obs_dim)


def _numpy_global_state() -> dict[str, Any]:
    st = np.random.get_state(legacy=False)
    return {**st, "state": {"key": torch.from_numpy(st["state"]["key"].astype(np.int64)),
                            "pos": int(st["state"]["pos"])}}  # fmt: skip


def _set_numpy_global_state(st: dict[str, Any]) -> None:
    key = st["state"]["key"].numpy().astype(np.uint32)
    np.random.set_state({**st, "state": {"key": key, "pos": int(st["state"]["pos"])}})


_BUFFER_FIELDS = ("observations", "actions", "rewards", "episode_starts", "values", "log_probs")


class OnPolicyAgent:
    """PPO, A2C or ACKTR behind the interface the training loop needs.

    ``act`` samples an action (and keeps V(s) and log pi(a|s) for the buffer); ``observe`` stores
    the transition and runs the algorithm's update whenever the rollout buffer is full.
    """

    def __init__(
        self, obs_dim: int, n_actions: int, algo: str, cfg: BaselineConfig, seed: int
    ) -> None:
        if algo not in ALGOS:
            raise ValueError(f"unknown algorithm {algo!r} (expected one of {', '.join(ALGOS)})")
        self.algo = algo
        self.cfg = cfg
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        self.model = make_model(algo, obs_dim, n_actions, cfg, seed)
        self.policy: ActorCriticPolicy = self.model.policy
        self.buffer = self.model.rollout_buffer
        self.buffer.reset()
        self.episodes_done = 0
        self.updates = 0  # rollouts trained on (SB3's own _n_updates counts PPO's epochs)
        # V(s) and pi(.|s) of the last act(): the log-probability is taken of the executed action
        self._pending: tuple[Tensor, Any] | None = None

    @property
    def env_steps(self) -> int:
        return int(self.model.num_timesteps)

    def act(self, obs: np.ndarray) -> tuple[int, np.ndarray]:
        """Sample a ~ pi(.|s); returns (a, the action probabilities)."""
        self.policy.set_training_mode(False)
        obs_t = _obs_tensor(obs)
        with torch.no_grad():
            dist = self.policy.get_distribution(obs_t)
            value = self.policy.predict_values(obs_t)  # (1, 1)
            action = dist.get_actions()  # (1,)
            probs = dist.distribution.probs[0].numpy()  # (A,)
        self._pending = (value, dist)
        return int(action[0]), probs

    def value(self, obs: np.ndarray) -> Tensor:
        with torch.no_grad():
            return self.policy.predict_values(_obs_tensor(obs))  # (1, 1)

    def observe(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        episode_start: bool,
    ) -> None:
        """Store (s, a, r) as SB3's ``collect_rollouts`` does and update when the buffer is full.

        ``action`` is the action that was executed (the action inspector may have replaced the
        sampled one); it is stored with its log-probability under the policy that acted, so the
        update learns from what happened. A truncated (time-limit) step bootstraps:
        r + gamma V(s'), so the return does not pretend the task ended there.
        """
        if self._pending is None:
            raise RuntimeError("observe() without a preceding act()")
        value, dist = self._pending
        self._pending = None
        with torch.no_grad():
            log_prob = dist.log_prob(torch.tensor([int(action)]))  # (1,)
        if truncated and not terminated:
            reward = reward + self.model.gamma * float(self.value(next_obs)[0, 0])
        self.buffer.add(
            np.asarray(obs, dtype=np.float32).reshape(1, -1),
            np.array([[action]]),
            np.array([reward], dtype=np.float32),
            np.array([episode_start], dtype=np.float32),
            value,
            log_prob,
        )
        self.model.num_timesteps += 1
        if self.buffer.full:
            done = terminated or truncated
            last = torch.zeros(1, 1) if done else self.value(next_obs)  # unused when done
            self.buffer.compute_returns_and_advantage(
                last_values=last, dones=np.array([done], dtype=np.float32)
            )
            self.model.train()
            self.updates += 1
            self.buffer.reset()

    # -- state ----------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs, at an episode boundary (tensors and plain data)."""
        n = int(self.buffer.pos)
        return {
            "algo": self.algo,
            "policy": self.policy.state_dict(),
            "optimizer": self.policy.optimizer.state_dict(),
            "buffer": {
                "pos": n,
                **{k: torch.from_numpy(getattr(self.buffer, k)[:n].copy()) for k in _BUFFER_FIELDS},
            },
            "env_steps": self.env_steps,
            "updates": self.updates,
            "sb3_n_updates": int(self.model._n_updates),
            "episodes_done": self.episodes_done,
            "torch_rng": torch.get_rng_state(),
            "numpy_rng": _numpy_global_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["algo"] != self.algo:
            raise ValueError(f"state is for algo {state['algo']!r}, agent is {self.algo!r}")
        self.policy.load_state_dict(state["policy"])
        self.policy.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
        self.buffer.reset()
        n = int(state["buffer"]["pos"])
        if not 0 <= n < self.buffer.buffer_size:
            raise ValueError(f"rollout position {n} outside a buffer of {self.buffer.buffer_size}")
        for k in _BUFFER_FIELDS:
            getattr(self.buffer, k)[:n] = state["buffer"][k].numpy()
        self.buffer.pos = n
        self.model.num_timesteps = int(state["env_steps"])
        self.updates = int(state["updates"])
        self.model._n_updates = int(state["sb3_n_updates"])
        self.episodes_done = int(state["episodes_done"])
        torch.set_rng_state(state["torch_rng"])
        _set_numpy_global_state(state["numpy_rng"])


def train_episodes(
    env: gym.Env,
    agent: OnPolicyAgent,
    *,
    episodes: int,
    run_seed: int,
    mode: str,
    start_episode: int = 0,
) -> Iterator[dict[str, Any]]:
    """The training loop: episodes ``start_episode .. episodes - 1``, one CSV row each.

    Episode ``e`` is reset with ``episode_seed(run_seed, e)``, as for K-DQN. When a row is
    yielded the agent is at an episode boundary (any update that the last step triggered is
    done), so a checkpoint taken then resumes exactly.
    """
    prefs = getattr(env.unwrapped, "set_action_preferences", None)
    for e in range(start_episode, episodes):
        rec = EpisodeRecorder(algo=agent.algo, mode=mode, seed=run_seed, episode=e, phase="train")
        obs, info = env.reset(seed=episode_seed(run_seed, e))
        rec.start(info)
        start = True
        while True:
            action, probs = agent.act(obs)
            if prefs is not None:
                prefs(probs)  # the action inspector orders its priority list by them
            next_obs, reward, terminated, truncated, info = env.step(action)
            rec.step(float(reward), bool(terminated), bool(truncated), info)
            executed = int(
                info.get("action_executed", action)
            )  # see safety.layer.Decision.executed
            agent.observe(
                obs, executed, float(reward), next_obs, bool(terminated), bool(truncated), start
            )
            start = False
            if terminated or truncated:
                break
            obs = next_obs
        agent.episodes_done = e + 1
        yield rec.row()


# ------------------------------------------------------------------------------------------------
# Greedy policy of a checkpoint (eval, run --policy)


class GreedyActorCritic:
    """The deterministic action of a trained policy: argmax_a pi(a|s).

    ``q_values`` returns the action probabilities pi(.|s) (the name is the one the episode
    runners call; the action inspector uses them as preferences), so ``select_action`` /
    ``act`` give the policy's deterministic action.
    """

    def __init__(self, policy: ActorCriticPolicy, n_actions: int, info: dict[str, Any]) -> None:
        self.policy = policy
        self.policy.set_training_mode(False)
        self.n_actions = int(n_actions)
        self.info = dict(info)
        self.algo: str = str(self.info.get("algo", "checkpoint"))

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.policy.get_distribution(_obs_tensor(obs)).distribution.probs[0].numpy()

    def select_action(self, q: np.ndarray) -> int:
        return int(np.argmax(q))

    def act(self, obs: np.ndarray) -> int:
        return self.select_action(self.q_values(obs))


def make_policy_network(obs_dim: int, n_actions: int, cfg: BaselineConfig) -> ActorCriticPolicy:
    """An untrained actor-critic of the layout that :func:`make_model` builds (for loading)."""
    obs_space, act_space = _spaces(obs_dim, n_actions)
    with torch.random.fork_rng():  # its random initialisation is overwritten; keep the global RNG
        return ActorCriticPolicy(obs_space, act_space, lambda _: 0.0, **_policy_kwargs(cfg))


def config_class(algo: str) -> type:
    try:
        return CONFIGS[algo]
    except KeyError:
        raise ValueError(f"unknown algorithm {algo!r}") from None
