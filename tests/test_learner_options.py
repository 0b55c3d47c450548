"""The learner's DQN-family options (each off by default): Double DQN, the dueling head, on their
own, with n-step returns, in checkpoints and through ``kdqn-sumo train``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from kdqn_sumo.cli.evaluate import load_policy
from kdqn_sumo.learning.heads import DuelingHead
from kdqn_sumo.learning.kan import KAN, KanConfig
from kdqn_sumo.learning.learner import (
    MLP,
    DQNAgent,
    LearnerConfig,
    ReplayBatch,
    double_td_target,
    load_checkpoint,
    make_q_network,
    td_target,
)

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


def test_the_options_are_off_by_default() -> None:
    cfg = LearnerConfig()
    assert (cfg.double, cfg.dueling) == (False, False)
    assert isinstance(make_q_network("kdqn", 3, 2, cfg), KAN)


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
# Through the command line (CartPole, a few episodes)

FAST = {  # the cartpole preset, but updates from the first episodes on
    "learning_starts": 30,
    "train_freq": 1,
    "gradient_steps": 1,
    "target_update_interval": 20,
    "buffer_size": 400,
    "eps_decay_steps": 300,
}
OPTIONS = {
    "double": {"double": True},
    "double-n-step": {"double": True, "n_step": 3},
    "dueling": {"dueling": True},
    "dueling-double": {"dueling": True, "double": True},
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
    algo = "kdqn" if option in ("double-n-step", "dueling") else "dqn"
    code, stdout, err = _train(cli, out, algo, 4, {**FAST, **OPTIONS[option]})
    assert code == 0, err
    assert "4/4 episodes" in stdout
    learner = json.loads((out / "config.json").read_text())["learner"]
    assert all(learner[k] == v for k, v in OPTIONS[option].items())
    ckpt = load_checkpoint(out / "checkpoint.pt")
    assert ckpt["agent"]["grad_steps"] > 0
    q_state = ckpt["agent"]["q_net"]
    assert all(k.startswith("body.") for k in q_state) == ("dueling" in OPTIONS[option])
    # the greedy policy of the checkpoint is the trained network, dueling head and all
    policy = load_policy(out / "checkpoint.pt")
    assert isinstance(policy.q_net, DuelingHead) == ("dueling" in OPTIONS[option])
    agent = DQNAgent(4, 2, algo, LearnerConfig(**{**FAST, **OPTIONS[option]}), seed=0)
    agent.q_net.load_state_dict(q_state)
    obs = np.array([0.01, -0.2, 0.03, 0.1], np.float32)
    assert np.array_equal(policy.q_values(obs), agent.q_values(obs))
