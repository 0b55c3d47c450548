"""The benchmark algorithms PPO, A2C and ACKTR: K-FAC maths, ``train``/``eval``/``run`` from the
command line on the roundabout and on CartPole, exact resume, bad checkpoints, and learning."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from kdqn_sumo.cli.evaluate import load_policy
from kdqn_sumo.learning import baselines
from kdqn_sumo.learning.kfac import KFAC, kl_step_scale, layer_factors, precondition
from kdqn_sumo.learning.learner import episode_seed, load_checkpoint
from kdqn_sumo.world.metrics import CSV_COLUMNS

ALGOS = ("ppo", "a2c", "acktr")
# Short rollouts, so that a few episodes hold several updates and end mid-rollout.
SMALL = {
    "ppo": {"n_steps": 16, "batch_size": 8, "n_epochs": 2},
    "a2c": {"n_steps": 8},
    "acktr": {"n_steps": 8},
}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _config(tmp_path: Path, algo: str) -> Path:
    path = tmp_path / f"{algo}.json"
    path.write_text(json.dumps(SMALL[algo]), encoding="utf-8")
    return path


def _vec(m: torch.Tensor) -> torch.Tensor:
    """Column-stacking vec(M), the convention of A (x) G."""
    return m.T.reshape(-1)


# ------------------------------------------------------------------------------------------------
# K-FAC


def test_layer_factors_are_the_per_sample_definitions() -> None:
    gen = torch.Generator().manual_seed(0)
    layer = nn.Linear(3, 2)
    x = torch.randn(5, 3, generator=gen)
    actions = torch.tensor([0, 1, 1, 0, 1])
    y = layer(x)
    y.retain_grad()
    loss = -torch.log_softmax(y, dim=1)[torch.arange(5), actions].mean()
    loss.backward()
    big_a, big_g = layer_factors(x, y.grad, bias=True)
    # per sample: a_bar = [x; 1], g = d(-log p_i)/dy_i = softmax(y_i) - onehot(a_i)
    a_bar = torch.cat([x, torch.ones(5, 1)], dim=1)
    g = torch.softmax(y.detach(), dim=1) - torch.eye(2)[actions]
    want_a = sum(torch.outer(r, r) for r in a_bar) / 5
    want_g = sum(torch.outer(r, r) for r in g) / 5
    torch.testing.assert_close(big_a, want_a)
    torch.testing.assert_close(big_g, want_g)


def test_precondition_is_the_damped_kronecker_inverse() -> None:
    gen = torch.Generator().manual_seed(1)
    ma, mg = torch.randn(4, 4, generator=gen), torch.randn(2, 2, generator=gen)
    big_a, big_g = ma @ ma.T, mg @ mg.T  # symmetric PSD factors
    grad = torch.randn(2, 4, generator=gen)  # [dW | db] of a 3 -> 2 layer
    damping = 0.1
    got = precondition(grad, big_a, big_g, damping)
    fisher = torch.kron(big_a, big_g) + damping * torch.eye(8)
    want = torch.linalg.solve(fisher.double(), _vec(grad).double()).float()
    torch.testing.assert_close(_vec(got), want, rtol=1e-5, atol=1e-6)
    # the other Kronecker order is a different matrix: the test tells the conventions apart
    wrong = torch.linalg.solve(torch.kron(big_g, big_a) + damping * torch.eye(8), _vec(grad))
    assert not torch.allclose(_vec(got), wrong, atol=1e-3)


def _one_sample_setup(lr: float, kl_clip: float) -> tuple[nn.Linear, KFAC, torch.Tensor]:
    """A Linear layer, the K-FAC statistics of ONE sample (for which the Fisher is exactly
    A (x) G) and the gradient of a regression loss; returns (layer, optimizer, Fisher)."""
    gen = torch.Generator().manual_seed(2)
    layer = nn.Linear(3, 2)
    opt = KFAC(layer, lr=lr, momentum=0.0, damping=0.05, kl_clip=kl_clip)
    x1 = torch.randn(1, 3, generator=gen)
    with opt.record_statistics():
        opt.zero_grad()
        (-torch.log_softmax(layer(x1), dim=1)[0, 1]).backward()
    # the per-sample gradient j of the Fisher loss, from autograd: F = j j^T
    j = _vec(torch.cat([layer.weight.grad, layer.bias.grad[:, None]], dim=1)).double()
    fisher = torch.outer(j, j)
    x, t = torch.randn(6, 3, generator=gen), torch.randn(6, 2, generator=gen)
    opt.zero_grad()
    ((layer(x) - t) ** 2).mean().backward()
    return layer, opt, fisher


def _flat(layer: nn.Linear) -> torch.Tensor:
    return _vec(torch.cat([layer.weight.detach(), layer.bias.detach()[:, None]], dim=1)).double()


def test_kfac_step_is_the_exact_damped_natural_gradient_for_one_sample() -> None:
    layer, opt, fisher = _one_sample_setup(lr=0.01, kl_clip=1e6)  # the KL clip inactive
    grad = _vec(torch.cat([layer.weight.grad, layer.bias.grad[:, None]], dim=1)).double()
    before = _flat(layer)
    opt.step()
    assert opt.last_scale == 1.0
    want = -0.01 * torch.linalg.solve(fisher + 0.05 * torch.eye(8, dtype=torch.float64), grad)
    torch.testing.assert_close(_flat(layer) - before, want, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("lr", [0.001, 10.0])
def test_kl_clip_bounds_the_quadratic_kl_of_the_step(lr: float) -> None:
    kl_clip = 1e-3
    layer, opt, fisher = _one_sample_setup(lr=lr, kl_clip=kl_clip)
    before = _flat(layer)
    opt.step()
    delta = _flat(layer) - before
    kl = 0.5 * float(delta @ (fisher + 0.05 * torch.eye(8, dtype=torch.float64)) @ delta)
    if lr == 10.0:  # the clip is active: the step lies on the trust-region boundary
        assert opt.last_scale < 1.0
        assert kl == pytest.approx(kl_clip, rel=1e-3)
    else:  # a small step is left alone
        assert opt.last_scale == 1.0 and 0.0 < kl < kl_clip


def test_kl_step_scale_and_coverage_checks() -> None:
    assert kl_step_scale(0.0, lr=0.25, kl_clip=1e-3) == 1.0
    assert kl_step_scale(float("nan"), lr=0.25, kl_clip=1e-3) == 0.0
    assert kl_step_scale(2.0, lr=0.1, kl_clip=1e-3) == pytest.approx((2e-3 / 0.02) ** 0.5)
    with pytest.raises(ValueError, match="not covered: 1.weight"):
        KFAC(nn.Sequential(nn.Linear(2, 2), nn.LayerNorm(2)))
    opt = KFAC(nn.Linear(2, 2))
    with pytest.raises(RuntimeError, match="before any record_statistics"):
        opt.step()


def test_running_factors_average_and_survive_state_dict() -> None:
    layer = nn.Linear(2, 1)
    opt = KFAC(layer, stat_decay=0.5)
    xs = [torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 2.0]])]
    for x in xs:
        with opt.record_statistics():
            opt.zero_grad()
            layer(x).sum().backward()
    a1, _ = layer_factors(xs[0], torch.ones(1, 1), bias=True)
    a2, _ = layer_factors(xs[1], torch.ones(1, 1), bias=True)
    torch.testing.assert_close(opt.state[layer.weight]["A"], 0.5 * a1 + 0.5 * a2)
    other = KFAC(nn.Linear(2, 1), stat_decay=0.5)
    other.load_state_dict(opt.state_dict())
    torch.testing.assert_close(other.state[other.layers[0].weight]["A"], 0.5 * a1 + 0.5 * a2)


# ------------------------------------------------------------------------------------------------
# The command line on the roundabout


@pytest.mark.parametrize("algo", ALGOS)
def test_train_on_the_roundabout_writes_csv_config_checkpoint_and_evaluates(
    cli, tmp_path: Path, algo: str
) -> None:
    cfg = _config(tmp_path, algo)
    argv = ("train", "--algo", algo, "--mode", "normal", "--seed", "3", "--episodes", "3",
            "--checkpoint-every", "2", "--config", cfg)  # fmt: skip
    code, stdout, stderr = cli(*argv, "--out", tmp_path / "a")
    assert code == 0, stderr
    out = tmp_path / "a"
    assert {p.name for p in out.iterdir()} == {"config.json", "episodes.csv", "checkpoint.pt"}
    assert f"{algo} on normal: 3/3 episodes" in stdout
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["algo"] == algo and config["run"]["preset"] == "paper"
    assert config["run"]["inspector"] is True and config["run"]["horizon"] == 8
    want = dataclasses.asdict(baselines.preset("paper", algo)) | SMALL[algo]
    assert config["learner"] == {k: list(v) if isinstance(v, tuple) else v for k, v in want.items()}
    with open(out / "episodes.csv", encoding="utf-8") as fh:
        assert fh.readline().strip().split(",") == list(CSV_COLUMNS)
    rows = _rows(out / "episodes.csv")
    assert [r["episode"] for r in rows] == ["0", "1", "2"]
    assert {(r["algo"], r["mode"], r["phase"], r["seed"]) for r in rows} == {
        (algo, "normal", "train", "3")
    }
    assert all(int(r["collision"]) + int(r["arrived"]) + int(r["truncated"]) == 1 for r in rows)
    ckpt = load_checkpoint(out / "checkpoint.pt")
    steps = sum(int(r["steps"]) for r in rows)
    assert len(ckpt["rows"]) == 3 and ckpt["agent"]["env_steps"] == steps
    assert ckpt["agent"]["updates"] == steps // SMALL[algo]["n_steps"] > 0

    # same seed -> same CSV (the episodes are seeded by (seed, episode), the learner by seed)
    assert cli(*argv, "--out", tmp_path / "b")[0] == 0
    assert (out / "episodes.csv").read_text() == (tmp_path / "b" / "episodes.csv").read_text()

    # greedy evaluation of the checkpoint, and `run --policy CHECKPOINT`
    code, stdout, stderr = cli(
        "eval",
        "--checkpoint",
        out / "checkpoint.pt",
        "--episodes",
        "2",
        "--csv",
        tmp_path / "e.csv",
    )
    assert code == 0, stderr
    assert f"eval {algo} on normal: 2 episodes" in stdout
    assert [(r["algo"], r["phase"]) for r in _rows(tmp_path / "e.csv")] == [(algo, "eval")] * 2
    code, stdout, stderr = cli(
        "run", "--policy", out / "checkpoint.pt", "--episodes", "1", "--csv", tmp_path / "r.csv",
        "--no-progress",
    )  # fmt: skip
    assert code == 0, stderr
    assert _rows(tmp_path / "r.csv")[0]["algo"] == algo


def test_inspector_and_mpc_flags_reach_the_environment(cli, tmp_path: Path) -> None:
    code, _, stderr = cli(
        "train", "--algo", "a2c", "--mode", "hard", "--episodes", "2", "--no-inspector",
        "--no-mpc", "--horizon", "3", "--out", tmp_path / "run",
    )  # fmt: skip
    assert code == 0, stderr
    run = json.loads((tmp_path / "run" / "config.json").read_text())["run"]
    assert (run["mode"], run["inspector"], run["mpc"], run["horizon"]) == ("hard", False, False, 3)
    rows = _rows(tmp_path / "run" / "episodes.csv")
    assert all(r["inspector_overrides"] == "0" and r["mpc_solves"] == "0" for r in rows)
    policy = load_policy(tmp_path / "run" / "checkpoint.pt")
    assert policy.info["env_kwargs"] == {"mode": "hard", "inspector": False, "mpc": False,
                                         "horizon": 3, "planner": True}  # fmt: skip


# ------------------------------------------------------------------------------------------------
# CartPole: resume, bad checkpoints, the greedy policy


def _cartpole(cli, out: Path, algo: str, episodes: int, *extra: str, cfg: Path | None = None):
    config = () if cfg is None else ("--config", cfg)
    return cli(
        "train", "--algo", algo, "--env", "CartPole-v1", "--seed", "1", "--episodes",
        str(episodes), "--checkpoint-every", "3", "--out", out, *config, *extra,
    )  # fmt: skip


@pytest.mark.parametrize("algo", ALGOS)
def test_resumed_run_is_bit_identical(cli, tmp_path: Path, algo: str) -> None:
    """Stopped at an episode boundary inside a rollout, resumed: same rows, same network."""
    cfg = _config(tmp_path, algo)
    assert _cartpole(cli, tmp_path / "a", algo, 10, cfg=cfg)[0] == 0
    assert _cartpole(cli, tmp_path / "b", algo, 5, cfg=cfg)[0] == 0
    ckpt = load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert ckpt["agent"]["buffer"]["pos"] > 0  # a partly filled rollout was carried over
    code, _, stderr = _cartpole(cli, tmp_path / "b", algo, 10, "--resume")
    assert code == 0, stderr
    a, b = (tmp_path / d / "episodes.csv" for d in "ab")
    assert a.read_text() == b.read_text()
    pa = load_checkpoint(tmp_path / "a" / "checkpoint.pt")["agent"]
    pb = load_checkpoint(tmp_path / "b" / "checkpoint.pt")["agent"]
    assert pa["updates"] == pb["updates"] > 0
    assert all(torch.equal(pa["policy"][k], pb["policy"][k]) for k in pa["policy"])


def test_bad_checkpoints_are_one_line_errors(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _cartpole(cli, out, "acktr", 2)[0] == 0
    path = out / "checkpoint.pt"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    for argv in (
        ("eval", "--checkpoint", path, "--episodes", "1", "--csv", tmp_path / "e.csv"),
        ("run", "--policy", path, "--episodes", "1", "--csv", tmp_path / "e.csv"),
        ("train", "--algo", "acktr", "--env", "CartPole-v1", "--seed", "1", "--out", out,
         "--resume"),
    ):  # fmt: skip
        code, _, stderr = cli(*argv)
        assert code == 2, argv
        assert len(stderr.strip().splitlines()) == 1 and "truncated or corrupt" in stderr
    assert not (tmp_path / "e.csv").exists()
    # readable, ours, but without the policy
    ckpt = {"format": "kdqn_sumo.checkpoint/1", "run": {"algo": "ppo", "env_id": "CartPole-v1"}}
    torch.save({**ckpt, "learner": {}, "obs_dim": 4, "n_actions": 2, "agent": {}}, path)
    code, _, stderr = cli("eval", "--checkpoint", path, "--csv", tmp_path / "e.csv")
    assert code == 2 and "not a usable kdqn_sumo checkpoint" in stderr


def test_greedy_policy_is_the_most_probable_action(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _cartpole(cli, out, "ppo", 2)[0] == 0
    policy = load_policy(out / "checkpoint.pt")
    assert policy.info["algo"] == "ppo" and policy.info["env_id"] == "CartPole-v1"
    obs = [0.01, -0.02, 0.03, 0.0]
    probs = policy.q_values(obs)
    assert probs.shape == (2,) and probs.sum() == pytest.approx(1.0, abs=1e-6)
    assert policy.act(obs) == int(probs.argmax())


def test_resume_refuses_another_algorithm(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _cartpole(cli, out, "a2c", 1)[0] == 0
    code, _, stderr = _cartpole(cli, out, "ppo", 2, "--resume")
    assert code == 2 and "algo='a2c'" in stderr


def test_episode_seeds_are_shared_with_the_dqn_runs() -> None:
    """Each algorithm resets episode e with the same seed (the traffic of a run is the same)."""
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    agent = baselines.OnPolicyAgent(4, 2, "a2c", baselines.A2CConfig(n_steps=4), seed=0)
    seen = []
    reset = env.reset

    def spy(*, seed=None, options=None):
        seen.append(seed)
        return reset(seed=seed, options=options)

    env.reset = spy  # type: ignore[method-assign]
    list(baselines.train_episodes(env, agent, episodes=3, run_seed=7, mode="m"))
    assert seen == [episode_seed(7, e) for e in range(3)]


@pytest.mark.parametrize("algo", ALGOS)
def test_resume_on_the_roundabout_is_exact(cli, tmp_path: Path, algo: str) -> None:
    cfg = _config(tmp_path, algo)
    argv = ("train", "--algo", algo, "--mode", "hard", "--seed", "2", "--checkpoint-every", "1")
    assert cli(*argv, "--episodes", "4", "--config", cfg, "--out", tmp_path / "a")[0] == 0
    assert cli(*argv, "--episodes", "2", "--config", cfg, "--out", tmp_path / "b")[0] == 0
    code, _, stderr = cli(*argv, "--episodes", "4", "--resume", "--out", tmp_path / "b")
    assert code == 0, stderr
    a, b = (tmp_path / d / "episodes.csv" for d in "ab")
    assert a.read_text() == b.read_text()


# ------------------------------------------------------------------------------------------------
# Learning


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS)
def test_learns_cartpole(cli, tmp_path: Path, algo: str) -> None:
    """Seed 0, rl-zoo-style preset: the 20-episode mean return passes 150 (a random policy's is
    ~22, the initial policies' 20-40) within the first 12 000 steps. Measured: ppo at 5.9k
    steps, a2c 6.9k, acktr 5.6k (seeds 1-2: 5.2k-8.4k)."""
    code, _, stderr = cli(
        "train", "--algo", algo, "--env", "CartPole-v1", "--seed", "0", "--episodes", "150",
        "--out", tmp_path / "run",
    )  # fmt: skip
    assert code == 0, stderr
    rows = _rows(tmp_path / "run" / "episodes.csv")
    returns = [float(r["reward"]) for r in rows]
    steps, crossed_at = 0, None
    for i, r in enumerate(rows):
        steps += int(r["steps"])
        if i >= 19 and sum(returns[i - 19 : i + 1]) / 20 >= 150.0:
            crossed_at = steps
            break
    assert crossed_at is not None and crossed_at <= 12_000, (crossed_at, returns[-20:])
    assert sum(returns[:20]) / 20 < 60  # it did start from a poor policy


def test_rollouts_hold_the_executed_action_with_its_log_probability() -> None:
    agent = baselines.OnPolicyAgent(4, 3, "ppo", baselines.PPOConfig(n_steps=8), seed=0)
    obs = np.zeros(4, np.float32)
    proposed, probs = agent.act(obs)
    executed = (proposed + 1) % 3  # the safety layer replaced it
    agent.observe(obs, executed, 1.0, obs, False, False, True)
    assert int(agent.buffer.actions[0, 0, 0]) == executed
    assert float(agent.buffer.log_probs[0, 0]) == pytest.approx(math.log(probs[executed]), rel=1e-5)
