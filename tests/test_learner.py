"""The (K-)DQN learner (paper, Sec. III-A): helpers, replay memory, agent, CartPole."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from kdqn_sumo.learning.kan import KAN, KanConfig
from kdqn_sumo.learning.learner import (
    MLP,
    DQNAgent,
    GreedyPolicy,
    LearnerConfig,
    ReplayBatch,
    ReplayMemory,
    episode_seed,
    hard_update,
    linear_schedule,
    make_q_network,
    preset,
    run_episode,
    td_target,
    train_episodes,
)
from kdqn_sumo.world.metrics import EpisodeRecorder

SMALL = dataclasses.replace(
    LearnerConfig(), buffer_size=300, learning_starts=40, train_freq=2, target_update_interval=25
)


def test_linear_schedule() -> None:
    assert linear_schedule(0.9, 0.1, 100, 0) == pytest.approx(0.9)
    assert linear_schedule(0.9, 0.1, 100, 50) == pytest.approx(0.5)
    assert linear_schedule(0.9, 0.1, 100, 100) == pytest.approx(0.1)
    assert linear_schedule(0.9, 0.1, 100, 10_000) == pytest.approx(0.1)
    assert linear_schedule(0.9, 0.1, 0, 0) == pytest.approx(0.1)


def test_td_target_is_eq2() -> None:
    rewards = torch.tensor([1.0, -2.0, 0.5])
    dones = torch.tensor([0.0, 1.0, 0.0])
    next_q = torch.tensor([[1.0, 3.0], [10.0, 20.0], [-1.0, -4.0]])
    y = td_target(rewards, dones, next_q, gamma=0.9)
    assert torch.allclose(y, torch.tensor([1.0 + 0.9 * 3.0, -2.0, 0.5 + 0.9 * -1.0]))


@pytest.mark.parametrize("algo", ["kdqn", "dqn"])
def test_hard_update_copies_and_decouples(algo: str) -> None:
    cfg = LearnerConfig()
    src = make_q_network(algo, 6, 3, cfg, generator=torch.Generator().manual_seed(0))
    dst = make_q_network(algo, 6, 3, cfg, generator=torch.Generator().manual_seed(1))
    x = torch.randn(4, 6)
    with torch.no_grad():
        assert not torch.allclose(src(x), dst(x))
        hard_update(dst, src)
        assert torch.equal(src(x), dst(x))  # also through the KAN's cached inference path
        for p in src.parameters():
            p.add_(0.5)
        assert not torch.allclose(src(x), dst(x))


def test_make_q_network_same_widths() -> None:
    cfg = LearnerConfig(hidden=(32, 16))
    kan = make_q_network("kdqn", 35, 5, cfg)
    mlp = make_q_network("dqn", 35, 5, cfg)
    assert isinstance(kan, KAN) and isinstance(mlp, MLP)
    assert kan.widths == mlp.widths == (35, 32, 16, 5)
    assert kan(torch.zeros(2, 35)).shape == mlp(torch.zeros(2, 35)).shape == (2, 5)
    with pytest.raises(ValueError, match="unknown algorithm"):
        make_q_network("ppo", 35, 5, cfg)


def test_replay_memory_ring_sample_and_state() -> None:
    mem = ReplayMemory(capacity=5, obs_dim=2)
    for i in range(7):
        mem.add(np.array([i, -i]), i % 3, float(i), np.array([i + 1, -i - 1]), terminated=i == 6)
    assert len(mem) == 5 and mem.pos == 2
    # the oldest two transitions were overwritten
    assert sorted(mem.rewards.tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    batch = mem.sample(64, np.random.default_rng(0))
    assert batch.obs.shape == batch.next_obs.shape == (64, 2)
    assert batch.actions.dtype == torch.int64 and batch.dones.dtype == torch.float32
    assert torch.equal(batch.next_obs, batch.obs + torch.tensor([1.0, -1.0]))  # pairs kept together
    assert torch.equal(batch.dones, (batch.rewards == 6.0).float())
    other = ReplayMemory(capacity=5, obs_dim=2)
    other.load_state_dict(mem.state_dict())
    a = mem.sample(16, np.random.default_rng(1))
    b = other.sample(16, np.random.default_rng(1))
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    with pytest.raises(ValueError):
        ReplayMemory(4, 2).load_state_dict(mem.state_dict())


def test_episode_seeds_are_deterministic_and_held_out_disjoint() -> None:
    train = {episode_seed(s, e) for s in range(3) for e in range(2000)}
    held = {episode_seed(s, e, held_out=True) for s in range(3) for e in range(2000)}
    assert episode_seed(1, 7) == episode_seed(1, 7)
    assert max(train) < 2**30 <= min(held) and max(held) < 2**31
    assert len(train) == 6000  # no accidental collisions between runs or episodes


def test_epsilon_decays_from_0_9_to_0_1() -> None:
    agent = DQNAgent(4, 2, "dqn", LearnerConfig(eps_decay_steps=100), seed=0)
    assert agent.epsilon == pytest.approx(0.9)
    agent.env_steps = 50
    assert agent.epsilon == pytest.approx(0.5)
    agent.env_steps = 1000
    assert agent.epsilon == pytest.approx(0.1)


def _fill(agent: DQNAgent, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n):
        obs = rng.standard_normal(agent.obs_dim)
        agent.observe(
            obs,
            int(rng.integers(agent.n_actions)),
            float(rng.standard_normal()),
            obs * 0.9,
            bool(rng.random() < 0.05),
        )


@pytest.mark.parametrize("algo", ["kdqn", "dqn"])
def test_same_seed_same_run_and_state_roundtrip(algo: str) -> None:
    a = DQNAgent(4, 2, algo, SMALL, seed=3)
    b = DQNAgent(4, 2, algo, SMALL, seed=3)
    _fill(a, 120)
    _fill(b, 120)
    assert a.grad_steps == b.grad_steps > 0
    assert all(
        torch.equal(x, y)
        for x, y in zip(a.q_net.state_dict().values(), b.q_net.state_dict().values(), strict=True)
    )
    # a copy restored from the state continues exactly like the original
    c = DQNAgent(4, 2, algo, SMALL, seed=99)
    c.load_state_dict(a.state_dict())
    obs = np.ones(4)
    assert [a.act(obs) for _ in range(20)] == [c.act(obs) for _ in range(20)]
    _fill(a, 60, seed=1)
    _fill(c, 60, seed=1)
    assert a.last_loss == c.last_loss
    assert all(
        torch.equal(x, y)
        for x, y in zip(a.q_net.state_dict().values(), c.q_net.state_dict().values(), strict=True)
    )


def test_learning_moves_q_towards_the_td_target() -> None:
    """On a fixed batch with r = 1, done = 1, repeated gradient steps drive Q(s, a) to 1."""
    cfg = dataclasses.replace(LearnerConfig(lr=1e-2), max_grad_norm=None, huber=False)
    for algo in ("kdqn", "dqn"):
        agent = DQNAgent(3, 2, algo, cfg, seed=0)
        batch = ReplayBatch(
            obs=torch.randn(16, 3, generator=torch.Generator().manual_seed(1)),
            actions=torch.zeros(16, dtype=torch.int64),
            rewards=torch.ones(16),
            next_obs=torch.zeros(16, 3),
            dones=torch.ones(16),
        )
        first = float(agent.gradient_step(batch))
        for _ in range(300):
            last = float(agent.gradient_step(batch))
        assert last < first * 1e-2, algo
        with torch.no_grad():
            assert torch.allclose(agent.q_net(batch.obs)[:, 0], torch.ones(16), atol=0.05)


def test_kan_regularization_enters_the_loss() -> None:
    base = LearnerConfig()
    reg = dataclasses.replace(base, kan=dataclasses.replace(base.kan, lambda1=1e-2, lambda2=1e-3))
    batch = ReplayBatch(
        torch.zeros(8, 3),
        torch.zeros(8, dtype=torch.int64),
        torch.zeros(8),
        torch.zeros(8, 3),
        torch.ones(8),
    )
    plain = DQNAgent(3, 2, "kdqn", base, seed=0)
    with_r = DQNAgent(3, 2, "kdqn", reg, seed=0)
    expected_r = with_r.q_net.regularization().item()
    assert expected_r > 0
    assert float(with_r.gradient_step(batch)) == pytest.approx(
        float(plain.gradient_step(batch)) + expected_r, rel=1e-5
    )


def _same_agent_in(dtype: torch.dtype, agent: DQNAgent) -> DQNAgent:
    """``agent`` with its networks (and a fresh optimizer) in ``dtype``."""
    agent.q_net.to(dtype)
    agent.target_net.to(dtype)
    agent._params = list(agent.q_net.parameters())
    agent.optimizer = torch.optim.Adam(agent._params, lr=agent.cfg.lr, fused=True)
    return agent


@pytest.mark.parametrize(
    ("cfg", "dtype", "obs_dim", "n_actions"),
    [
        (preset("paper", "kdqn"), torch.float32, 35, 5),
        (preset("paper", "kdqn"), torch.float64, 35, 5),
        (  # a group size that is not a power of two (mean's backward divides by 3)
            LearnerConfig(
                hidden=(12, 6),
                lr=1e-2,
                kan=KanConfig(lambda1=1e-3, lambda2=1e-4, share_group_size=3, spline_order=2),
            ),
            torch.float32,
            7,
            4,
        ),
    ],
    ids=["paper-float32", "paper-float64", "group3-float32"],
)
def test_closed_form_regularization_gradient_is_bit_identical_to_autograd(
    cfg: LearnerConfig, dtype: torch.dtype, obs_dim: int, n_actions: int
) -> None:
    """The gradient step adds R(theta)'s closed-form gradient after the loss's backward; the
    reference backpropagates R(theta) (``KAN.regularization``). Losses, (clipped) gradients
    and parameters after every Adam step are equal bit for bit, not only close."""
    agents = [
        _same_agent_in(dtype, DQNAgent(obs_dim, n_actions, "kdqn", cfg, seed=7)) for _ in range(2)
    ]
    reference, fast = agents
    reference._autograd_regularization = True
    assert fast._regularized and not fast._autograd_regularization
    start = fast._params[0].detach().clone()
    g = torch.Generator().manual_seed(11)
    b = 32
    for step in range(20):
        batch = ReplayBatch(
            torch.randn(b, obs_dim, generator=g, dtype=dtype),
            torch.randint(0, n_actions, (b,), generator=g),
            torch.randn(b, generator=g, dtype=dtype),
            torch.randn(b, obs_dim, generator=g, dtype=dtype),
            (torch.rand(b, generator=g) < 0.1).to(dtype),
        )
        losses = [agent.gradient_step(batch) for agent in agents]
        assert torch.equal(losses[0], losses[1]), step
        for p_ref, p_fast in zip(reference._params, fast._params, strict=True):
            assert torch.equal(p_ref.grad, p_fast.grad), step
            assert torch.equal(p_ref, p_fast), step
        if step % 5 == 4:
            for agent in agents:
                hard_update(agent.target_net, agent.q_net)
    assert not torch.equal(fast._params[0], start)  # the parameters did move


class _PreferenceEnv(gym.Env):
    """A 3-step toy env with the roundabout's ``set_action_preferences`` hook."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Discrete(5)

    def __init__(self) -> None:
        self.prefs: list[np.ndarray] = []
        self.t = 0

    def set_action_preferences(self, q: np.ndarray) -> None:
        self.prefs.append(np.array(q))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(3, np.float32), {}

    def step(self, action: int):
        self.t += 1
        return np.full(3, self.t / 3, np.float32), 1.0, self.t >= 3, False, {"speed": 10.0}


def test_action_preferences_get_the_q_values_before_each_step() -> None:
    env = _PreferenceEnv()
    agent = DQNAgent(3, 5, "kdqn", LearnerConfig(), seed=0)
    rec = EpisodeRecorder(algo="kdqn", mode="toy", seed=0, episode=0)
    row = run_episode(env, GreedyPolicy(agent.q_net, 5), seed=1, recorder=rec)
    assert row["steps"] == 3 and len(env.prefs) == 3
    assert env.prefs[0].shape == (5,)
    assert np.allclose(env.prefs[0], agent.q_values(np.zeros(3)))
    assert np.allclose(env.prefs[1], agent.q_values(np.full(3, 1 / 3)))


def _solve_cartpole(algo: str, seed: int, budget: int) -> tuple[bool, int, float, float]:
    env = gym.make("CartPole-v1")
    agent = DQNAgent(4, 2, algo, preset("cartpole", algo), seed=seed)
    returns: list[float] = []
    t0 = time.perf_counter()
    try:
        for row in train_episodes(env, agent, episodes=10**6, run_seed=seed, mode="CartPole-v1"):
            returns.append(float(row["reward"]))
            if len(returns) >= 20 and np.mean(returns[-20:]) >= 475:
                return (
                    True,
                    agent.env_steps,
                    float(np.mean(returns[-20:])),
                    time.perf_counter() - t0,
                )
            if agent.env_steps >= budget:
                break
    finally:
        env.close()
    return False, agent.env_steps, float(np.mean(returns[-20:])), time.perf_counter() - t0


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["kdqn", "dqn"])
def test_learner_solves_cartpole(algo: str) -> None:
    """Mean return >= 475 over the last 20 (epsilon-greedy) training episodes within the budget."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the figures below were measured so; small networks gain nothing
    try:
        solved, steps, mean20, wall = _solve_cartpole(algo, seed=0, budget=120_000)
    finally:
        torch.set_num_threads(threads)
    print(f"{algo}: solved={solved} steps={steps} mean20={mean20:.1f} wall={wall:.1f}s")
    assert solved, f"{algo}: mean return {mean20:.1f} over the last 20 episodes after {steps} steps"


class _OverridingEnv(_PreferenceEnv):
    """Whatever the policy asks, the 'safety layer' executes SLOWER (4)."""

    def step(self, action: int):
        obs, r, term, trunc, info = super().step(action)
        return obs, r, term, trunc, {**info, "action_applied": 4, "action_executed": 4}


def test_the_replay_memory_holds_the_executed_action_not_the_proposed_one() -> None:
    env = _OverridingEnv()
    agent = DQNAgent(3, 5, "dqn", dataclasses.replace(LearnerConfig(), learning_starts=10), seed=0)
    rec = EpisodeRecorder(algo="dqn", mode="toy", seed=0, episode=0)
    run_episode(env, agent, seed=1, recorder=rec, learner=agent)
    assert len(agent.replay) == 3
    assert list(agent.replay.actions[:3]) == [4, 4, 4]


def test_dqn_wide_has_about_the_kans_parameter_count() -> None:
    from kdqn_sumo.learning.learner import make_q_network, wide_hidden

    cfg = LearnerConfig()
    count = {
        algo: sum(p.numel() for p in make_q_network(algo, 35, 5, cfg).parameters())
        for algo in ("kdqn", "dqn", "dqn-wide")
    }
    assert count["dqn"] == 35 * 64 + 64 + 64 * 5 + 5  # the same widths as the KAN: 2,629
    assert abs(count["dqn-wide"] - count["kdqn"]) <= 0.01 * count["kdqn"]
    assert wide_hidden(35, 5, cfg) == (626,)
    deeper = dataclasses.replace(cfg, hidden=(32, 32))
    kan = sum(p.numel() for p in make_q_network("kdqn", 35, 5, deeper).parameters())
    wide = sum(p.numel() for p in make_q_network("dqn-wide", 35, 5, deeper).parameters())
    assert len(wide_hidden(35, 5, deeper)) == 2 and abs(wide - kan) <= 0.02 * kan


def test_the_kdqn_paper_preset_has_eq8_and_eq9_on_as_the_study_chose():
    """studies/kdqn_hparams.toml chose them (results/kdqn_hparams/README.md); the MLPs keep the
    defaults."""
    from kdqn_sumo.learning.learner import LearnerConfig, make_q_network, preset

    cfg = preset("paper", "kdqn")
    assert cfg.lr == 1e-3
    assert (cfg.kan.lambda1, cfg.kan.lambda2, cfg.kan.share_group_size) == (1e-5, 1e-6, 4)
    for algo in ("dqn", "dqn-wide"):
        assert preset("paper", algo) == LearnerConfig()
    net = make_q_network("kdqn", 38, 5, cfg)
    hidden, out = net.layers
    assert hidden.group_size == 4 and out.group_size == 1  # the output layer is never shared
    assert net.has_regularization and float(net.regularization()) > 0.0


# ------------------------------------------------------------------------------------------------
# n-step returns (an option beside eq. 2)


def _stored(agent: DQNAgent) -> list[tuple[float, int, float, float, float, int]]:
    """(obs[0], action, reward, next_obs[0], done, steps) of every stored transition."""
    m = agent.replay
    return [
        (
            float(m.obs[i, 0]),
            int(m.actions[i]),
            round(float(m.rewards[i]), 5),
            float(m.next_obs[i, 0]),
            float(m.dones[i]),
            int(m.steps[i]),
        )
        for i in range(len(m))
    ]


def _play(agent: DQNAgent, rewards: list[float], end: str) -> None:
    """One episode of len(rewards) steps; obs t is [t, 0]; it ends terminated or truncated."""
    for t, r in enumerate(rewards):
        last = t == len(rewards) - 1
        agent.observe(
            np.array([t, 0.0]),
            t % 2,
            r,
            np.array([t + 1, 0.0]),
            last and end == "terminated",
            last and end == "truncated",
        )


def test_n_step_window_sums_discounted_rewards_and_flushes_at_the_end() -> None:
    cfg = dataclasses.replace(LearnerConfig(), n_step=3, gamma=0.5, learning_starts=10**6)
    agent = DQNAgent(2, 2, "dqn", cfg, seed=0)
    _play(agent, [1.0, 2.0, 4.0, 8.0], "terminated")
    assert _stored(agent) == [
        (0.0, 0, 1.0 + 0.5 * 2.0 + 0.25 * 4.0, 3.0, 0.0, 3),
        (1.0, 1, 2.0 + 0.5 * 4.0 + 0.25 * 8.0, 4.0, 1.0, 3),
        (2.0, 0, 4.0 + 0.5 * 8.0, 4.0, 1.0, 2),  # the shorter tail, done as the episode
        (3.0, 1, 8.0, 4.0, 1.0, 1),
    ]
    assert agent.env_steps == 4 and not agent._window
    # a truncated episode shorter than n: every transition bootstraps from the last state
    _play(agent, [1.0, 1.0], "truncated")
    assert _stored(agent)[4:] == [(0.0, 0, 1.5, 2.0, 0.0, 2), (1.0, 1, 1.0, 2.0, 0.0, 1)]


def test_n_step_target_discounts_the_bootstrap_by_gamma_to_the_steps() -> None:
    next_q = torch.tensor([[1.0, 3.0], [2.0, 0.0]])
    y = td_target(torch.tensor([1.0, 1.0]), torch.tensor([0.0, 1.0]), next_q, 0.5,
                  torch.tensor([2.0, 3.0]))  # fmt: skip
    assert torch.allclose(y, torch.tensor([1.0 + 0.25 * 3.0, 1.0]))
    # one step is eq. 2 exactly
    one = td_target(torch.tensor([1.0, 1.0]), torch.zeros(2), next_q, 0.5, torch.ones(2))
    assert torch.equal(one, td_target(torch.tensor([1.0, 1.0]), torch.zeros(2), next_q, 0.5))


def test_one_step_default_stores_every_transition_as_it_comes() -> None:
    agent = DQNAgent(2, 2, "dqn", dataclasses.replace(LearnerConfig(), learning_starts=10**6), 0)
    _play(agent, [1.0, 2.0], "truncated")
    assert _stored(agent) == [(0.0, 0, 1.0, 1.0, 0.0, 1), (1.0, 1, 2.0, 2.0, 0.0, 1)]
    with pytest.raises(ValueError, match="n_step"):
        LearnerConfig(n_step=0)


def test_n_step_replay_survives_a_checkpoint() -> None:
    cfg = dataclasses.replace(LearnerConfig(), n_step=2, learning_starts=10**6)
    a = DQNAgent(2, 2, "dqn", cfg, seed=0)
    _play(a, [1.0, 2.0, 3.0], "terminated")
    b = DQNAgent(2, 2, "dqn", cfg, seed=1)
    b.load_state_dict(a.state_dict())
    assert _stored(b) == _stored(a)
    state = a.state_dict()
    del state["replay"]["steps"]  # a checkpoint from before n-step returns: one-step transitions
    b.load_state_dict(state)
    assert [row[5] for row in _stored(b)] == [1, 1, 1]
