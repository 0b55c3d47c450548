"""The learner's DQN-family options (each off by default): Double DQN, the dueling head,
prioritized replay, on their own, with n-step returns, in checkpoints and through
``kdqn-sumo train``."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from kdqn_sumo.cli.evaluate import load_policy
from kdqn_sumo.config import config_from_dict, config_to_dict
from kdqn_sumo.learning.heads import DuelingHead
from kdqn_sumo.learning.kan import KAN, KanConfig
from kdqn_sumo.learning.learner import (
    MLP,
    DQNAgent,
    LearnerConfig,
    PrioritizedReplayMemory,
    ReplayBatch,
    ReplayMemory,
    double_td_target,
    load_checkpoint,
    make_q_network,
    td_target,
)

NEW_KEYS = ("double", "dueling", "prioritized", "per_alpha", "per_beta_start", "per_beta_steps",
            "per_eps")  # fmt: skip
SMALL = dataclasses.replace(
    LearnerConfig(), buffer_size=300, learning_starts=40, train_freq=2, target_update_interval=25
)


def _fill(agent: DQNAgent, n: int, seed: int = 0) -> None:
    """``n`` random transitions; the last ends its episode (checkpoints are taken between
    episodes: the n-step window is empty then)."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        obs = rng.standard_normal(agent.obs_dim)
        end = bool(rng.random() < 0.05) or i == n - 1
        agent.observe(
            obs, int(rng.integers(agent.n_actions)), float(rng.standard_normal()), obs * 0.9,
            end, False,
        )  # fmt: skip


def _params_equal(a: nn.Module, b: nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_the_options_are_off_by_default_and_checked() -> None:
    cfg = LearnerConfig()
    assert (cfg.double, cfg.dueling, cfg.prioritized) == (False, False, False)
    assert (cfg.per_alpha, cfg.per_beta_start, cfg.per_eps) == (0.6, 0.4, 1e-6)
    assert cfg.per_beta_steps == cfg.eps_decay_steps == 20_000
    agent = DQNAgent(3, 2, "kdqn", cfg, seed=0)
    assert type(agent.replay) is ReplayMemory and isinstance(agent.q_net, KAN)
    for bad in ({"per_alpha": -0.1}, {"per_beta_start": 1.5}, {"per_eps": 0.0},
                {"per_beta_steps": -1}):  # fmt: skip
        with pytest.raises(ValueError):
            LearnerConfig(**bad)


def test_a_config_saved_before_the_options_loads_with_them_off() -> None:
    """Checkpoints and config.json files written before the options lack their keys."""
    saved = config_to_dict(LearnerConfig(lr=1e-3))
    for key in NEW_KEYS:
        del saved[key]
    assert config_from_dict(LearnerConfig, saved) == LearnerConfig(lr=1e-3)


# ------------------------------------------------------------------------------------------------
# Double DQN


def test_double_target_takes_the_online_argmax_valued_by_the_target() -> None:
    rewards, dones = torch.tensor([1.0, 1.0, 2.0]), torch.tensor([0.0, 0.0, 1.0])
    target = torch.tensor([[2.0, 5.0], [4.0, -1.0], [9.0, 9.0]])
    online = torch.tensor([[3.0, 1.0], [0.0, 0.5], [1.0, 0.0]])  # argmax 0, 1, 0
    y = double_td_target(rewards, dones, target, online, 0.5)
    assert torch.allclose(y, torch.tensor([1.0 + 0.5 * 2.0, 1.0 + 0.5 * -1.0, 2.0]))
    # plain eq. 2 would take the target's own max: 5 and 4
    assert torch.allclose(td_target(rewards, dones, target, 0.5), torch.tensor([3.5, 3.0, 2.0]))
    # n-step: the bootstrap discounted by gamma^k of each transition
    k = torch.tensor([3.0, 1.0, 2.0])
    y = double_td_target(rewards, dones, target, online, 0.5, k)
    assert torch.allclose(y, torch.tensor([1.0 + 0.125 * 2.0, 1.0 - 0.5, 2.0]))


def _constant_mlp_agent(cfg: LearnerConfig) -> DQNAgent:
    """A DQN whose Q-network says (3, 1) and whose target network (2, 5) for every state."""
    agent = DQNAgent(2, 2, "dqn", dataclasses.replace(cfg, hidden=(3,), huber=False), seed=0)
    with torch.no_grad():
        for net, bias in ((agent.q_net, (3.0, 1.0)), (agent.target_net, (2.0, 5.0))):
            net[-1].weight.zero_()
            net[-1].bias.copy_(torch.tensor(bias))
    return agent


@pytest.mark.parametrize(("double", "steps", "expected"), [
    (True, 1, (3.0 - (1.0 + 0.5 * 2.0)) ** 2),  # online argmax 0, valued 2 by the target
    (False, 1, (3.0 - (1.0 + 0.5 * 5.0)) ** 2),  # plain: the target's max, 5
    (True, 2, (3.0 - (1.0 + 0.25 * 2.0)) ** 2),  # with 2-step returns: gamma^2
    (False, 2, (3.0 - (1.0 + 0.25 * 5.0)) ** 2),
])  # fmt: skip
def test_double_gradient_step_uses_the_hand_computed_target(
    double: bool, steps: int, expected: float
) -> None:
    cfg = dataclasses.replace(LearnerConfig(), gamma=0.5, double=double, n_step=steps)
    agent = _constant_mlp_agent(cfg)
    batch = ReplayBatch(
        torch.ones(1, 2), torch.zeros(1, dtype=torch.int64), torch.ones(1), torch.ones(1, 2),
        torch.zeros(1), torch.full((1,), float(steps)),
    )  # fmt: skip
    assert float(agent.gradient_step(batch)) == pytest.approx(expected)


def test_double_dqn_learns_with_the_kan_and_n_step() -> None:
    cfg = dataclasses.replace(SMALL, double=True, n_step=3)
    a, b = (DQNAgent(4, 3, "kdqn", cfg, seed=2) for _ in range(2))
    _fill(a, 150)
    _fill(b, 150)
    assert a.grad_steps > 0 and a.last_loss is not None and np.isfinite(a.last_loss)
    assert _params_equal(a.q_net, b.q_net)
    plain = DQNAgent(4, 3, "kdqn", dataclasses.replace(cfg, double=False), seed=2)
    _fill(plain, 150)
    assert not _params_equal(a.q_net, plain.q_net)  # the option does change the updates


# ------------------------------------------------------------------------------------------------
# Dueling head


@pytest.mark.parametrize("algo", ["kdqn", "dqn", "dqn-wide"])
def test_dueling_q_is_v_plus_a_minus_mean_a(algo: str) -> None:
    cfg = dataclasses.replace(LearnerConfig(hidden=(8,)), dueling=True)
    net = make_q_network(algo, 6, 4, cfg, generator=torch.Generator().manual_seed(0))
    assert isinstance(net, DuelingHead)
    assert isinstance(net.body, KAN if algo == "kdqn" else MLP)
    assert net.body.widths[-1] == 5  # V and four advantages
    x = torch.randn(7, 6, generator=torch.Generator().manual_seed(1))
    q = net(x)  # with autograd (the KAN's training node)
    value, adv = net.value_and_advantages(x)
    assert q.shape == (7, 4)
    assert torch.allclose(q, value + adv - adv.mean(dim=1, keepdim=True))
    assert torch.allclose(q.mean(dim=1), value.squeeze(1), atol=1e-6)  # the mean advantage is 0
    with torch.no_grad():  # and the inference path (the KAN's cached one) agrees
        assert torch.allclose(net(x), q, atol=1e-5)


@settings(max_examples=50, deadline=None)
@given(
    st.integers(1, 6).flatmap(
        lambda a: st.lists(
            st.lists(st.floats(-1e3, 1e3), min_size=a + 1, max_size=a + 1), min_size=1, max_size=5
        )
    )
)
def test_dueling_head_identities(rows: list[list[float]]) -> None:
    out = torch.tensor(rows, dtype=torch.float64)
    head = DuelingHead(nn.Identity(), out.shape[1] - 1)
    q = head(out)
    adv = out[:, 1:]
    assert torch.allclose(q.mean(dim=1), out[:, 0], atol=1e-9)  # V is the mean of Q
    assert torch.allclose(q - q.mean(dim=1, keepdim=True), adv - adv.mean(dim=1, keepdim=True))
    # argmax Q is argmax A: the greedy action does not depend on V
    assert torch.equal(q.argmax(dim=1), adv.argmax(dim=1)) or torch.allclose(
        q.gather(1, q.argmax(dim=1, keepdim=True)), q.gather(1, adv.argmax(dim=1, keepdim=True))
    )


def test_dueling_dqn_wide_keeps_about_the_dueling_kans_parameter_count() -> None:
    cfg = dataclasses.replace(LearnerConfig(), dueling=True)
    count = {
        algo: sum(p.numel() for p in make_q_network(algo, 35, 5, cfg).parameters())
        for algo in ("kdqn", "dqn-wide")
    }
    assert abs(count["dqn-wide"] - count["kdqn"]) <= 0.01 * count["kdqn"]


def test_dueling_kan_regularization_closed_form_equals_autograd() -> None:
    cfg = dataclasses.replace(
        LearnerConfig(hidden=(8,), lr=1e-2),
        dueling=True,
        kan=KanConfig(lambda1=1e-3, lambda2=1e-4, share_group_size=4),
    )
    ref, fast = (DQNAgent(5, 3, "kdqn", cfg, seed=4) for _ in range(2))
    ref._autograd_regularization = True
    assert fast._regularized and float(fast.q_net.regularization()) > 0
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        batch = ReplayBatch(
            torch.randn(16, 5, generator=g), torch.randint(0, 3, (16,), generator=g),
            torch.randn(16, generator=g), torch.randn(16, 5, generator=g), torch.zeros(16),
        )  # fmt: skip
        assert torch.equal(ref.gradient_step(batch), fast.gradient_step(batch))
    assert _params_equal(ref.q_net, fast.q_net)


# ------------------------------------------------------------------------------------------------
# Prioritized replay


def test_weighted_huber_loss_is_the_mean_of_weighted_per_sample_losses() -> None:
    cfg = dataclasses.replace(LearnerConfig(hidden=(4,)), max_grad_norm=None)
    a, b = (DQNAgent(3, 2, "dqn", cfg, seed=0) for _ in range(2))
    g = torch.Generator().manual_seed(3)
    batch = ReplayBatch(
        3 * torch.randn(8, 3, generator=g), torch.randint(0, 2, (8,), generator=g),
        5 * torch.randn(8, generator=g), torch.randn(8, 3, generator=g), torch.zeros(8),
    )  # fmt: skip
    w = torch.rand(8, generator=g)
    with torch.no_grad():
        y = td_target(batch.rewards, batch.dones, a.target_net(batch.next_obs), cfg.gamma)
        q = a.q_net(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
    per_sample = F.smooth_l1_loss(q, y, reduction="none")
    assert (per_sample != 0.5 * (q - y) ** 2).any()  # some errors past 1: Huber's linear part
    assert float(a.gradient_step(batch, w)) == pytest.approx(float((w * per_sample).mean()))
    assert torch.allclose(a.last_td_errors, y - q)
    # weights of 1 are the plain loss
    assert float(b.gradient_step(batch, torch.ones(8))) == pytest.approx(
        float(F.smooth_l1_loss(q, y))
    )


def test_an_update_sets_the_batch_priorities_to_its_td_errors() -> None:
    cfg = dataclasses.replace(SMALL, prioritized=True, learning_starts=10**6, per_alpha=0.7)
    agent = DQNAgent(4, 2, "dqn", cfg, seed=1)
    _fill(agent, 50)
    assert isinstance(agent.replay, PrioritizedReplayMemory)
    assert np.all(agent.replay.tree.values(slice(0, 50)) == 1.0)  # all new, at priority 1
    rng = copy.deepcopy(agent.rng)
    expected = agent.replay.sample_prioritized(cfg.batch_size, rng, agent.per_beta)
    agent.update()
    assert agent.grad_steps == 1
    td = agent.last_td_errors.numpy()
    leaves = agent.replay.tree.values(expected.indices)
    assert np.allclose(leaves, (np.abs(td) + cfg.per_eps) ** 0.7)
    untouched = np.setdiff1d(np.arange(50), expected.indices)
    assert np.all(agent.replay.tree.values(untouched) == 1.0)
    assert agent.replay.max_priority == max(1.0, float(np.abs(td).max()) + cfg.per_eps)


def test_beta_anneals_linearly_to_one() -> None:
    agent = DQNAgent(2, 2, "dqn", dataclasses.replace(LearnerConfig(), per_beta_steps=100), 0)
    assert agent.per_beta == pytest.approx(0.4)
    agent.env_steps = 50
    assert agent.per_beta == pytest.approx(0.7)
    agent.env_steps = 500
    assert agent.per_beta == 1.0


@pytest.mark.parametrize("algo", ["kdqn", "dqn"])
def test_prioritized_with_n_step_same_seed_same_run_and_checkpoint(algo: str) -> None:
    cfg = dataclasses.replace(SMALL, prioritized=True, n_step=3, double=True, dueling=True)
    a, b = (DQNAgent(4, 2, algo, cfg, seed=3) for _ in range(2))
    _fill(a, 120)
    _fill(b, 120)
    assert a.grad_steps == b.grad_steps > 0
    assert 3.0 in a.replay.steps[: len(a.replay)]  # n-step transitions stored
    assert not np.all(a.replay.tree.values(slice(0, len(a.replay))) == 1.0)  # priorities moved
    assert _params_equal(a.q_net, b.q_net)
    assert np.array_equal(a.replay.tree.nodes, b.replay.tree.nodes)
    # another seed draws other batches
    other = DQNAgent(4, 2, algo, cfg, seed=4)
    _fill(other, 120)
    assert not np.array_equal(a.replay.tree.nodes, other.replay.tree.nodes)
    # a copy restored from the state (priorities included) continues exactly like the original
    c = DQNAgent(4, 2, algo, cfg, seed=99)
    c.load_state_dict(a.state_dict())
    assert np.array_equal(c.replay.tree.nodes, a.replay.tree.nodes)
    assert c.replay.max_priority == a.replay.max_priority
    _fill(a, 60, seed=1)
    _fill(c, 60, seed=1)
    assert a.last_loss == c.last_loss
    assert _params_equal(a.q_net, c.q_net)
    assert np.array_equal(a.replay.tree.nodes, c.replay.tree.nodes)


# ------------------------------------------------------------------------------------------------
# Through the command line (CartPole, a few episodes)

FAST = {  # the cartpole preset, but updates from the first episodes on
    "learning_starts": 30,
    "train_freq": 1,
    "gradient_steps": 1,
    "target_update_interval": 20,
    "buffer_size": 400,
    "eps_decay_steps": 300,
    "per_beta_steps": 300,
}
OPTIONS = {
    "double": {"double": True},
    "double-n-step": {"double": True, "n_step": 3},
    "dueling": {"dueling": True},
    "dueling-double": {"dueling": True, "double": True},
    "prioritized": {"prioritized": True},
    "prioritized-mse": {"prioritized": True, "huber": False},
    "all": {"double": True, "dueling": True, "prioritized": True, "n_step": 3},
}


def _train(cli, out: Path, algo: str, episodes: int, config: dict | None, *extra: str):
    cfg = () if config is None else ("--config", json.dumps(config))
    return cli(
        "train", "--algo", algo, "--env", "CartPole-v1", "--episodes", str(episodes),
        "--out", out, "--checkpoint-every", "3", *cfg, *extra,
    )  # fmt: skip


@pytest.mark.parametrize("option", sorted(OPTIONS))
def test_train_with_each_option_completes_and_its_checkpoint_loads(cli, tmp_path, option):
    out = tmp_path / "run"
    algo = "kdqn" if option in ("double-n-step", "dueling", "all") else "dqn"
    code, stdout, err = _train(cli, out, algo, 4, {**FAST, **OPTIONS[option]})
    assert code == 0, err
    assert "4/4 episodes" in stdout
    learner = json.loads((out / "config.json").read_text())["learner"]
    assert all(learner[k] == v for k, v in OPTIONS[option].items())
    ckpt = load_checkpoint(out / "checkpoint.pt")
    assert ckpt["agent"]["grad_steps"] > 0
    assert ("priorities" in ckpt["agent"]["replay"]) == ("prioritized" in OPTIONS[option])
    q_state = ckpt["agent"]["q_net"]
    assert all(k.startswith("body.") for k in q_state) == ("dueling" in OPTIONS[option])
    # the greedy policy of the checkpoint is the trained network, dueling head and all
    policy = load_policy(out / "checkpoint.pt")
    assert isinstance(policy.q_net, DuelingHead) == ("dueling" in OPTIONS[option])
    agent = DQNAgent(4, 2, algo, LearnerConfig(**{**FAST, **OPTIONS[option]}), seed=0)
    agent.q_net.load_state_dict(q_state)
    obs = np.array([0.01, -0.2, 0.03, 0.1], np.float32)
    assert np.array_equal(policy.q_values(obs), agent.q_values(obs))


@pytest.mark.slow
def test_resumed_run_with_every_option_writes_the_same_rows(cli, tmp_path) -> None:
    config = {**FAST, **OPTIONS["all"], "gradient_steps": 4}
    assert _train(cli, tmp_path / "a", "kdqn", 8, config)[0] == 0
    assert _train(cli, tmp_path / "b", "kdqn", 4, config)[0] == 0
    code, _, err = _train(cli, tmp_path / "b", "kdqn", 8, None, "--resume")
    assert code == 0, err
    a, b = (tmp_path / d / "episodes.csv" for d in "ab")
    assert a.read_text() == b.read_text()
    ca, cb = (load_checkpoint(tmp_path / d / "checkpoint.pt")["agent"] for d in "ab")
    assert all(torch.equal(ca["q_net"][k], cb["q_net"][k]) for k in ca["q_net"])
    assert torch.equal(ca["replay"]["priorities"], cb["replay"]["priorities"])
