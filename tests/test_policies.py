"""The lookahead (kdqn_sumo.policies): exact copies of a running episode, and its choice."""

from __future__ import annotations

import pickle
import re

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from kdqn_sumo import ENV_ID
from kdqn_sumo.learning.learner import episode_seed
from kdqn_sumo.policies import Lookahead, LookaheadConfig, Outcome, branch, rule
from kdqn_sumo.world.records import Action

FASTER, SLOWER, LEFT, RIGHT, IDLE = (
    int(Action.FASTER), int(Action.SLOWER), int(Action.LANE_LEFT), int(Action.LANE_RIGHT),
    int(Action.IDLE),
)  # fmt: skip


def _record(env, obs, info) -> list:
    poses = sorted(env.unwrapped.adapter.vehicle_poses(), key=lambda p: p.id)
    return [obs.tobytes(), list(info.get("speed_samples", ())), poses]


def test_a_copy_continued_with_the_same_actions_is_the_original_byte_for_byte():
    """Hard traffic, 3 decisions in, then 25 decisions of mixed actions, with HDVs inserted
    meanwhile (where SUMO's saveState/loadState drifts): the copy's observations, the ego's
    speed samples and every vehicle's pose and speed equal the original's, bit for bit."""
    env = gym.make(ENV_ID, mode="hard")
    try:
        obs, _ = env.reset(seed=episode_seed(4, 0, held_out=True))
        for _ in range(3):
            obs, *_ = env.step(FASTER)
        ids_before = set(env.unwrapped.adapter.vehicle_ids())
        plan = [SLOWER, FASTER, LEFT, FASTER, IDLE, RIGHT, *[FASTER] * 19]
        (copy,) = branch(env, obs, [plan[0]], n_decisions=len(plan), actions=plan, record=True)
        trace, done, k = [], False, 0
        while not done and k < len(plan):
            obs, _, terminated, truncated, info = env.step(plan[k])
            trace.append(_record(env, obs, info))
            done, k = terminated or truncated, k + 1
        assert copy.decisions == k and len(pickle.loads(copy.trace)) == k
        assert copy.trace == pickle.dumps(trace)
        assert set(env.unwrapped.adapter.vehicle_ids()) - ids_before  # vehicles were inserted
    finally:
        env.close()


def test_copies_leave_no_trace_in_the_episode_or_its_sumo_files(tmp_path):
    """An episode driven by the lookahead (with SUMO's outputs and log kept) and the same
    episode replayed with the lookahead's actions in a fresh environment write the same SUMO
    files byte for byte: nothing a copy did reached the parent's simulation or its files."""
    seed = episode_seed(1, 2, held_out=True)
    outputs = {}
    actions: list[int] = []
    for name in ("lookahead", "replay"):
        out = tmp_path / name
        out.mkdir()
        env = gym.make(ENV_ID, mode="hard", sumo_output_dir=str(out))
        la = Lookahead(LookaheadConfig(horizon_s=4.0, parallel=2))
        try:
            obs, _ = env.reset(seed=seed)
            done, k = False, 0
            while not done:
                if name == "lookahead":
                    actions.append(la.act(obs, env))
                    assert len(la.last) == 5 and sorted(o.action for o in la.last) == [
                        0,
                        1,
                        2,
                        3,
                        4,
                    ]
                obs, _, terminated, truncated, _ = env.step(actions[k])
                done, k = terminated or truncated, k + 1
        finally:
            env.close()  # SUMO writes its files out
        # SUMO's XML files open with a comment of their date and options (paths): skip it
        outputs[name] = {p.name: _body(p.read_bytes()) for p in sorted(out.iterdir())}
    assert len(set(actions)) > 1  # the lookahead did not just press one button
    assert outputs["lookahead"].keys() == outputs["replay"].keys()
    assert any(name.endswith("_tripinfo.xml") for name in outputs["replay"])
    assert outputs["replay"]["ep00000_fcd.xml"].count(b"<vehicle ") > 100  # every step, every car
    for name, content in outputs["replay"].items():
        assert outputs["lookahead"][name] == content, name


def _body(content: bytes) -> bytes:
    """A SUMO file without what differs between two identical runs: the XML files' opening
    comment (the date and the options' paths), the log's load times ("done (2ms).")."""
    end = content.find(b"-->") if content.startswith(b"<?xml") else -1
    return re.sub(rb"\(\d+ms\)", b"", content[end + 3 :] if end >= 0 else content)


def _fake(action, collision=False, arrived=False, time_s=5.0, distance_m=50.0):
    return Outcome(action, collision, arrived, time_s, distance_m, 5)


@pytest.mark.parametrize(
    "outcomes, best",
    [
        # a collision loses to any collision-free outcome, however far it got
        ([_fake(FASTER, collision=True, distance_m=90), _fake(IDLE, distance_m=10)], IDLE),
        # an arrival beats more distance; among arrivals the sooner one wins
        ([_fake(FASTER, distance_m=99), _fake(LEFT, arrived=True, time_s=4.0)], LEFT),
        ([_fake(FASTER, arrived=True, time_s=4.0), _fake(RIGHT, arrived=True, time_s=3.5)], RIGHT),
        # otherwise the distance; equal outcomes go to the first tried, the rollout's action
        ([_fake(FASTER, distance_m=50), _fake(SLOWER, distance_m=51)], SLOWER),
        ([_fake(FASTER), _fake(IDLE), _fake(LEFT)], FASTER),
    ],
)
def test_the_lookahead_keeps_the_best_outcome(monkeypatch, outcomes, best):
    import kdqn_sumo.policies as policies

    seen = {}

    def fake_branch(env, obs, firsts, **kw):
        seen["firsts"] = list(firsts)
        seen["n"] = kw["n_decisions"]
        return outcomes

    monkeypatch.setattr(policies, "branch", fake_branch)
    env = gym.make(ENV_ID)  # not reset: the fake branch never touches SUMO
    try:
        assert Lookahead(LookaheadConfig(horizon_s=7.5)).act(np.zeros(3), env) == best
    finally:
        env.close()
    assert seen["firsts"][0] == FASTER and sorted(seen["firsts"]) == [0, 1, 2, 3, 4]
    assert seen["n"] == 8  # 7.5 s in decisions of 1 s, the first included


def test_a_copy_that_fails_is_reported_and_the_episode_goes_on():
    env = gym.make(ENV_ID, mode="normal")
    try:
        obs, _ = env.reset(seed=episode_seed(0, 1, held_out=True))
        with pytest.raises(RuntimeError, match="action must be in 0..4"):
            branch(env, obs, [7], n_decisions=1)
        obs, _, terminated, truncated, info = env.step(FASTER)  # the parent is untouched
        assert not info["collision"] and info["sim_time_s"] == pytest.approx(1.0)
    finally:
        env.close()


def test_rules_and_config_refuse_bad_values():
    assert rule("faster")(None, None) == FASTER and rule("idle")(None, None) == IDLE
    with pytest.raises(ValueError, match="unknown rule"):
        rule("left")
    for bad in (0.0, -2.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="lookahead-horizon"):
            LookaheadConfig(horizon_s=bad)
    with pytest.raises(ValueError, match="unknown rollout policy"):
        LookaheadConfig(rollout="random")


def test_run_policy_lookahead_writes_the_usual_csv_and_is_reproducible(cli, tmp_path):
    rows = []
    for name in ("a", "b"):
        csv = tmp_path / f"{name}.csv"
        argv = ["run", "--policy", "lookahead", "--lookahead-horizon", "3", "--mode", "normal"]
        code, out, _ = cli(*argv, "--episodes", "2", "--seed", "3", "--csv", csv, "--no-progress")
        assert code == 0 and "lookahead normal" in out
        rows.append(csv.read_bytes())
    assert rows[0] == rows[1]  # same seed, same CSV
    df = pd.read_csv(tmp_path / "a.csv")
    assert len(df) == 2 and set(df.algo) == {"lookahead"}
    meta = (tmp_path / "a.config.json").read_text()
    assert '"horizon_s": 3.0' in meta and '"rollout": "faster"' in meta


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--policy", "lookahead", "--lookahead-horizon", "0"], "--lookahead-horizon must be"),
        (["--policy", "faster", "--lookahead-horizon", "3"], "need --policy lookahead"),
        (["--policy", "faster", "--lookahead-rollout", "idle"], "need --policy lookahead"),
    ],
)
def test_run_refuses_bad_lookahead_flags_in_one_line(cli, tmp_path, argv, message):
    csv = tmp_path / "x.csv"
    code, _, err = cli("run", *argv, "--episodes", "1", "--csv", csv, "--no-progress")
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not csv.exists()
