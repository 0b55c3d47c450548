"""`kdqn-sumo run`: headless episodes, the per-episode CSV, SUMO outputs and bad input."""

from __future__ import annotations

import pandas as pd
import pytest

from kdqn_sumo.world.metrics import CSV_COLUMNS

REQUIRED = (
    "algo mode seed episode phase steps sim_time_s reward collision arrived truncated avg_speed_mps "
    "travel_time_s lane_changes inspector_overrides mpc_fallbacks min_ttc_s"
).split()


def test_random_policy_run_writes_one_row_per_episode(cli, tmp_path):
    csv = tmp_path / "out.csv"
    code, out, _ = cli(
        "run",
        "--mode",
        "hard",
        "--policy",
        "random",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--csv",
        csv,
        "--no-progress",
        "--no-inspector",
        "--no-mpc",
    )
    assert code == 0 and "collision rate" in out
    df = pd.read_csv(csv)
    assert list(df.columns) == list(CSV_COLUMNS) and set(REQUIRED) <= set(df.columns)
    assert len(df) == 3 and list(df.episode) == [0, 1, 2]
    assert set(df.phase) == {"eval"} and set(df["mode"]) == {"hard"} and set(df.algo) == {"random"}
    assert ((df.collision + df.arrived + df.truncated) == 1).all()
    assert (df.avg_speed_mps >= 0).all() and (df.steps > 0).all()


def test_same_seed_same_csv(cli, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for path in (a, b):
        code, _, _ = cli(
            "run",
            "--policy",
            "random",
            "--episodes",
            "2",
            "--seed",
            "9",
            "--csv",
            path,
            "--no-progress",
            "--no-inspector",
            "--no-mpc",
        )
        assert code == 0
    assert a.read_text() == b.read_text()


def test_idm_reference_policy(cli, tmp_path):
    csv = tmp_path / "idm.csv"
    code, _, _ = cli("run", "--policy", "idm", "--episodes", "2", "--csv", csv, "--no-progress")
    assert code == 0
    df = pd.read_csv(csv)
    assert (df.collision == 0).all() and set(df.algo) == {"idm"}


def test_sumo_output_keeps_tripinfo_fcd_and_collisions(cli, tmp_path):
    out_dir = tmp_path / "sumo"
    code, _, _ = cli(
        "run",
        "--policy",
        "random",
        "--episodes",
        "2",
        "--csv",
        tmp_path / "x.csv",
        "--sumo-output",
        out_dir,
        "--no-progress",
        "--no-inspector",
        "--no-mpc",
    )
    assert code == 0
    # SUMO finishes an episode's files when the next episode is loaded or the simulation closes
    for ep in ("ep00000", "ep00001"):
        for kind in ("tripinfo", "fcd", "collision"):
            path = out_dir / f"{ep}_{kind}.xml"
            assert path.is_file() and path.read_text().rstrip().endswith(">")
    assert "<timestep" in (out_dir / "ep00000_fcd.xml").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--mode", "extreme"), "unknown mode"),
        (("--episodes", "-3"), "must be >= 0"),
        (("--policy", "/no/such/checkpoint.pt"), "unknown policy"),
        (("--route-file", "/no/such.rou.xml"), "not found"),
        (("--net", "/no/such.net.xml"), "not found"),
        (("--horizon", "-2"), "horizon"),
        (("--inspector-config", '{"nope": 1}'), "unknown key(s) nope"),
        (("--inspector-config", '{"horizon_steps": 3}'), "set by the env (--horizon"),
        (("--inspector-config", '{"leader_reach": -1}'), "leader_reach must be non-negative"),
        (("--inspector-config", '{"leader_reach": "x"}'), "expected a number"),
        (("--inspector-config", "{nope"), "not valid JSON"),
        (("--inspector-config", "/no/such.json"), "cannot read it"),
    ],
)
def test_bad_input_one_line_exit_2_no_csv(cli, tmp_path, args, message):
    csv = tmp_path / "never.csv"
    code, _, err = (
        cli("run", *args, "--csv", csv, "--episodes", "1", "--no-progress")
        if "--episodes" not in args
        else cli("run", *args, "--csv", csv, "--no-progress")
    )
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in err
    assert not csv.exists()


def test_malformed_route_file(cli, tmp_path):
    bad = tmp_path / "bad.rou.xml"
    bad.write_text("<routes><vehicle id='x'")
    csv = tmp_path / "never.csv"
    code, _, err = cli("run", "--route-file", bad, "--csv", csv, "--episodes", "1", "--no-progress")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "bad.rou.xml" in err
    assert not csv.exists()


def test_csv_path_that_is_a_directory(cli, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    target = locked / "x.csv"
    code, _, err = cli("run", "--csv", tmp_path, "--episodes", "1", "--no-progress")
    assert code == 2 and "directory" in err
    assert not target.exists()


def test_existing_csv_is_not_clobbered_by_a_failing_run(cli, tmp_path):
    csv = tmp_path / "keep.csv"
    csv.write_text("precious\n")
    code, _, _ = cli("run", "--mode", "extreme", "--csv", csv, "--episodes", "1", "--no-progress")
    assert code == 2 and csv.read_text() == "precious\n"


def test_run_seeds_give_disjoint_episodes_the_ones_eval_uses(cli, tmp_path):
    from kdqn_sumo.learning.learner import episode_seed

    seen = {}
    for seed in (0, 1):
        csv = tmp_path / f"s{seed}.csv"
        code, _, _ = cli(
            "run", "--policy", "idle", "--episodes", "3", "--seed", seed, "--csv", csv,
            "--no-progress", "--no-inspector", "--no-mpc",
        )  # fmt: skip
        assert code == 0
        seen[seed] = list(pd.read_csv(csv).episode_seed)
        assert seen[seed] == [episode_seed(seed, i, held_out=True) for i in range(3)]
    assert not set(seen[0]) & set(seen[1])


def test_the_constant_floors_and_the_distance_driven(cli, tmp_path):
    rows = {}
    for policy in ("idle", "faster"):
        csv = tmp_path / f"{policy}.csv"
        code, out, _ = cli(
            "run", "--policy", policy, "--mode", "normal", "--episodes", "4", "--seed", "2",
            "--csv", csv, "--no-progress", "--no-inspector", "--no-mpc",
        )  # fmt: skip
        assert code == 0 and out.startswith(f"{policy} normal:")
        rows[policy] = df = pd.read_csv(csv)
        assert set(df.algo) == {policy}
        # distance is the ground speed integrated over the episode's time
        assert df.distance_m.to_numpy() == pytest.approx(
            (df.avg_speed_mps * df.sim_time_s).to_numpy(), rel=1e-3, abs=0.05
        )
    idle, faster = rows["idle"], rows["faster"]
    # IDLE keeps the initial 10 m/s target, which the direct tracking holds from the start
    assert idle.distance_m.sum() / idle.sim_time_s.sum() == pytest.approx(10.0, abs=0.05)
    assert faster.distance_m.sum() / faster.sim_time_s.sum() > 12.0


def test_an_unknown_policy_names_the_choices(cli, tmp_path):
    code, _, err = cli("run", "--policy", "fastest", "--csv", tmp_path / "x.csv")
    assert code == 2 and "faster, idle" in err and not (tmp_path / "x.csv").exists()


def test_every_ego_collision_has_sumos_role_type_and_lane(cli, tmp_path):
    """The CSV says who hit whom (SUMO's collider / victim), SUMO's type and the lane; nothing
    for an episode without a collision. Seed 0 of random hard without the inspector: episode 3
    is a junction collision the ego causes, 4 a junction collision in which an HDV hits the
    ego, 8 a lateral one (its lane change), 10 a rear-end collision the ego causes."""
    csv = tmp_path / "c.csv"
    code, _, _ = cli(
        "run", "--mode", "hard", "--policy", "random", "--episodes", "11", "--seed", "0",
        "--csv", csv, "--no-progress", "--no-inspector",
    )  # fmt: skip
    assert code == 0
    df = pd.read_csv(csv, keep_default_na=False)
    hit, clear = df[df["collision"] == 1], df[df["collision"] == 0]
    assert len(hit) >= 3 and not clear.empty
    assert set(hit["collision_role"]) <= {"collider", "victim"}
    assert (hit["collision_type"] != "").all() and (hit["collision_lane"] != "").all()
    assert (clear[["collision_role", "collision_type", "collision_lane"]] == "").all().all()
    rows = df.set_index("episode")
    assert tuple(rows.loc[3, ["collision_role", "collision_type"]]) == ("collider", "junction")
    assert rows.loc[3, "collision_lane"].startswith(":")  # inside a junction
    assert tuple(rows.loc[8, ["collision_role", "collision_type"]]) == ("collider", "side")
    assert tuple(rows.loc[10, ["collision_role", "collision_type"]]) == ("collider", "collision")
    assert tuple(rows.loc[4, ["collision_role", "collision_type"]]) == ("victim", "junction")


def test_keep_right_moves_to_the_right_entrance_lane_then_presses_faster():
    """The rule-based reference: LANE_RIGHT while on an entrance's left lane, FASTER after;
    an ego starting on the right lane never changes lane."""
    import gymnasium as gym

    from kdqn_sumo import ENV_ID
    from kdqn_sumo.cli.run import keep_right, make_policy
    from kdqn_sumo.env import FASTER, LANE_RIGHT
    from kdqn_sumo.errors import UserError
    from kdqn_sumo.world.records import Road

    check = make_policy("keep-right", 0)[3]
    cartpole = gym.make("CartPole-v1")
    with pytest.raises(UserError, match="only for the roundabout"):
        check(cartpole)
    cartpole.close()
    env = gym.make(ENV_ID, mode="normal", inspector=False, mpc=False)
    check(env)  # before reset, as `run` calls it
    try:
        for start_lane in (1, 0):
            obs, _ = env.reset(seed=3, options={"ego_lane": start_lane, "entry_arm": 0})
            actions, lanes = [], []
            while env.unwrapped.ego_state.road is Road.APPROACH:
                lanes.append(env.unwrapped.ego_state.lane_index)
                actions.append(keep_right(obs, env))
                obs, _, terminated, truncated, _ = env.step(actions[-1])
                assert not (terminated or truncated)
            assert lanes[0] == start_lane
            if start_lane == 1:
                assert actions[0] == LANE_RIGHT and set(actions[1:]) == {FASTER}
                assert lanes[1:] and set(lanes[1:]) == {0}
            else:
                assert set(actions) == {FASTER} and set(lanes) == {0}
    finally:
        env.close()


def test_inspector_config_reaches_the_env_and_its_record(cli, tmp_path):
    """``--inspector-config`` overrides the inspector's fields in the env the episodes run in,
    and config.json records them; the fields the env sets itself (T_n from --horizon) stay the
    env's."""
    import json

    csv = tmp_path / "a.csv"
    code, _, err = cli(
        "run", "--policy", "faster", "--episodes", "1", "--seed", "3", "--horizon", "6",
        "--inspector-config", '{"ego_leader_reach": 40, "leader_reach": 50}', "--csv", csv,
        "--no-progress",
    )  # fmt: skip
    assert code == 0, err
    env = json.loads(csv.with_suffix(".config.json").read_text())["env"]
    ic = env["inspector_config"]
    assert ic["ego_leader_reach"] == 40 and ic["leader_reach"] == 50
    assert ic["margin_lateral"] == 1.05 and env["horizon"] == 6
