"""The environment driven by the tools people already use: Stable-Baselines3 and Gymnasium's
vector environments. Each must see exactly the episodes a single environment gives on the same
seeds.

libsumo holds one simulation per process, so environments that run side by side live in worker
processes (``SubprocVecEnv``, ``AsyncVectorEnv``); ``DummyVecEnv`` (all environments in this
process) works with one.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import kdqn_sumo  # noqa: F401  (registers the id in the worker processes too: they import this)
from kdqn_sumo import ENV_ID

FAST = {"inspector": False, "mpc": False}  # the env alone: quick decisions for learning tests


def make_env() -> gym.Env:
    """A module-level factory, so that worker processes can unpickle it by reference."""
    return gym.make(ENV_ID, mode="normal")


def single_rollout(seed: int, actions, **kw) -> list[tuple[np.ndarray, float, bool]]:
    """(obs, reward, done) of one episode on one environment, the reset first (reward 0)."""
    env = gym.make(ENV_ID, **kw)
    try:
        obs, _ = env.reset(seed=seed)
        out = [(obs, 0.0, False)]
        for a in actions:
            obs, r, term, trunc, _ = env.step(a)
            out.append((obs, float(r), term or trunc))
            if term or trunc:
                break
        return out
    finally:
        env.close()


def test_sb3_env_checker_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(ENV_ID, render_mode="rgb_array")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, warn=True, skip_render_check=False)
        sb3 = [w for w in caught if "stable_baselines3" in w.filename]
        assert not sb3, [str(w.message) for w in sb3]
    finally:
        env.close()


@pytest.mark.filterwarnings("ignore:.*nothing is shown")  # its human-mode check, off-screen
def test_gymnasium_env_checker_with_rendering():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, render_mode="rgb_array").unwrapped
    try:
        check_env(env, skip_render_check=False)
    finally:
        env.close()


# A user's script: kdqn_sumo imported at the top, so that SubprocVecEnv's workers (forkserver,
# which imports the main module first) know the id too.
SUBPROC_SCRIPT = """
import sys

import numpy as np

import kdqn_sumo  # noqa: F401
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

if __name__ == "__main__":
    actions = [int(a) for a in sys.argv[2].split(",")]
    # make_vec_env passes render_mode="rgb_array" and seeds worker i with seed + i
    env = make_vec_env("kdqn_sumo/Roundabout-v0", n_envs=2, seed=40, vec_env_cls=SubprocVecEnv)
    obs, rewards = [env.reset()], [np.zeros(2)]
    for a in actions:
        o, r, _, _ = env.step(np.array([a, a]))
        obs.append(o)
        rewards.append(r)
    frames = env.env_method("render")
    assert env.get_attr("render_mode") == ["rgb_array"] * 2
    assert all(f.shape == (600, 600, 3) and f.dtype == np.uint8 for f in frames)
    env.close()
    np.savez(sys.argv[1], obs=np.array(obs), rewards=np.array(rewards))
"""


def test_sb3_make_vec_env_subproc_runs_the_seeded_episodes(tmp_path):
    import subprocess
    import sys

    actions = [3, 3, 1, 4, 1, 2]
    script, out = tmp_path / "user_script.py", tmp_path / "steps.npz"
    script.write_text(SUBPROC_SCRIPT)
    done = subprocess.run(
        [sys.executable, str(script), str(out), ",".join(map(str, actions))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    steps = np.load(out)
    assert not np.array_equal(steps["obs"][0, 0], steps["obs"][0, 1])  # two seeds, two scenes
    for i in range(2):
        ref = single_rollout(40 + i, actions)  # up to the end of its first episode
        for k, (r_obs, r_reward, r_done) in enumerate(ref):
            if not r_done:  # at an episode's end SB3 returns the next episode's first obs
                assert np.array_equal(steps["obs"][k, i], r_obs)
            assert steps["rewards"][k, i] == pytest.approx(r_reward)


def test_sb3_ppo_trains_on_a_dummy_vec_env_and_evaluate_policy_matches_a_hand_loop():
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = make_vec_env(ENV_ID, n_envs=1, seed=0, vec_env_cls=DummyVecEnv, env_kwargs=FAST)
    try:
        model = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=2, seed=0, device="cpu")
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=256)
        assert model.num_timesteps >= 256
        assert any(
            not torch.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True)
        )
    finally:
        venv.close()
    eval_env = make_vec_env(ENV_ID, n_envs=1, seed=123, vec_env_cls=DummyVecEnv, env_kwargs=FAST)
    try:
        rewards, lengths = evaluate_policy(
            model, eval_env, n_eval_episodes=2, deterministic=True, return_episode_rewards=True
        )
    finally:
        eval_env.close()
    # The same two episodes by hand: seed 123, then the env's own next seed.
    env = gym.make(ENV_ID, **FAST)
    try:
        hand_rewards, hand_lengths = [], []
        for k in range(2):
            obs, _ = env.reset(seed=123 if k == 0 else None)
            total, n, done = 0.0, 0, False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, r, term, trunc, _ = env.step(int(action))
                total, n, done = total + r, n + 1, term or trunc
            hand_rewards.append(total)
            hand_lengths.append(n)
    finally:
        env.close()
    assert lengths == hand_lengths
    assert rewards == pytest.approx(hand_rewards, abs=1e-4)


def test_gymnasium_async_vector_env_gives_the_single_env_episodes():
    seeds = [7, 8]
    rng = np.random.default_rng(0)
    actions = [int(a) for a in rng.integers(5, size=80)]
    venv = gym.vector.AsyncVectorEnv([make_env, make_env], context="forkserver")
    try:
        obs, _ = venv.reset(seed=seeds)
        steps = [(obs, np.zeros(2), np.zeros(2, bool))]
        done = np.zeros(2, bool)
        for a in actions:
            obs, rewards, term, trunc, _ = venv.step(np.array([a, a]))
            steps.append((obs, rewards, term | trunc))
            done |= term | trunc
            if done.all():
                break
    finally:
        venv.close()
    for i, seed in enumerate(seeds):
        ref = single_rollout(seed, actions)
        assert ref[-1][2], "the reference episode ends within the actions"
        for (obs, rewards, ended), (r_obs, r_reward, r_done) in zip(steps, ref, strict=False):
            assert np.array_equal(obs[i], r_obs)
            assert rewards[i] == pytest.approx(r_reward) and bool(ended[i]) == r_done
