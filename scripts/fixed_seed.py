"""Fixed-seed checks: the sha256 of every CSV (and checkpoint) a fixed set of short commands writes.

Run it before and after a change that must not change behaviour (a refactor, a file move) and
compare the two lists: every hash must be equal::

    python scripts/fixed_seed.py --out /tmp/before.txt
    ... the change ...
    python scripts/fixed_seed.py --out /tmp/after.txt
    diff /tmp/before.txt /tmp/after.txt

The commands: ``run`` with the named policies (faster, random, idm) in both modes with the whole
safety layer (planner, inspector, MPC: the default), one without it, one with SUMO's traffic
measures and its outputs kept (the per-decision logs are hashed too); short ``train`` runs of
K-DQN and PPO as preset, and of K-DQN, DQN, PPO and ACKTR with updates; then ``run`` with two
trained K-DQN checkpoints and ``eval`` of the K-DQN, DQN and PPO ones.
Every command runs in a fresh temporary folder, one after the other, with one thread.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
RUN_EPISODES = 8
TRAIN_EPISODES = 6
CHECKPOINT_EPISODES = 4
# The default presets make no update within a few episodes (K-DQN starts learning after 1,000
# steps, PPO's rollout is 512): the "learning" runs shrink them so that gradient steps happen.
DQN_LEARNING = '{"learning_starts": 32, "batch_size": 16, "target_update_interval": 40}'
TRAINS = (  # (out folder, algo, --config or "")
    ("train_kdqn_normal", "kdqn", ""),
    ("train_ppo_normal", "ppo", ""),
    ("train_kdqn_learning", "kdqn", DQN_LEARNING),
    ("train_dqn_learning", "dqn", DQN_LEARNING),
    ("train_ppo_learning", "ppo", '{"n_steps": 32, "batch_size": 16, "n_epochs": 2}'),
    ("train_acktr_normal", "acktr", ""),  # n_steps 32: K-FAC updates
)


def commands() -> list[tuple[str, list[str], list[str]]]:
    """(name, kdqn-sumo arguments, the files to hash, relative to the work folder)."""
    out: list[tuple[str, list[str], list[str]]] = []
    common = ["--seed", "7", "--episodes", str(RUN_EPISODES), "--no-progress"]
    for policy in ("faster", "random", "idm"):
        for mode in ("normal", "hard"):
            name = f"run_{policy}_{mode}"
            argv = ["run", "--policy", policy, "--mode", mode, *common, "--csv", f"{name}.csv"]
            out.append((name, argv, [f"{name}.csv"]))
    name = "run_random_hard_plain"
    argv = ["run", "--policy", "random", "--mode", "hard", "--no-inspector", "--no-mpc"]
    out.append((name, [*argv, *common, "--csv", f"{name}.csv"], [f"{name}.csv"]))
    name = "run_idm_normal_outputs"
    argv = ["run", "--policy", "idm", "--mode", "normal", "--traffic-measures"]
    argv += ["--seed", "7", "--episodes", "3", "--no-progress", "--sumo-output", "sumo_out"]
    logs = [f"sumo_out/ep{e:05d}_decisions.csv" for e in range(3)]
    out.append((name, [*argv, "--csv", f"{name}.csv"], [f"{name}.csv", *logs]))
    for name, algo, config in TRAINS:
        argv = ["train", "--algo", algo, "--mode", "normal", "--seed", "3"]
        argv += ["--episodes", str(TRAIN_EPISODES), "--out", name]
        if config:
            argv += ["--config", config]
        # the checkpoint too: its bytes change if it pickled anything by module path
        out.append((name, argv, [f"{name}/episodes.csv", f"{name}/checkpoint.pt"]))
    for trained in ("train_kdqn_normal", "train_kdqn_learning"):
        name = f"run_{trained.removeprefix('train_')}_checkpoint"
        argv = ["run", "--policy", f"{trained}/checkpoint.pt", "--mode", "normal", "--seed", "7"]
        argv += ["--episodes", str(CHECKPOINT_EPISODES), "--no-progress", "--csv", f"{name}.csv"]
        out.append((name, argv, [f"{name}.csv"]))
    for trained in ("train_kdqn_learning", "train_dqn_learning", "train_ppo_learning"):
        name = f"eval_{trained.removeprefix('train_')}_checkpoint"
        argv = ["eval", "--checkpoint", f"{trained}/checkpoint.pt", "--mode", "normal"]
        argv += ["--episodes", str(CHECKPOINT_EPISODES), "--seed", "5", "--csv", f"{name}.csv"]
        out.append((name, argv, [f"{name}.csv"]))
    return out


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=None, help="also write the hashes here")
    p.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    args = p.parse_args(argv)
    work = Path(args.keep or tempfile.mkdtemp(prefix="kdqn_fixed_seed_")).resolve()
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, **CHILD_ENV}
    lines = []
    for name, cli_args, files in commands():
        t0 = time.monotonic()
        done = subprocess.run(
            [sys.executable, "-m", "kdqn_sumo.cli", *cli_args],
            cwd=work, env=env, capture_output=True, text=True,
        )  # fmt: skip
        if done.returncode != 0:
            print(done.stdout + done.stderr, file=sys.stderr)
            print(f"{name}: exit status {done.returncode}", file=sys.stderr)
            return 1
        for f in files:
            lines.append(f"{sha256(work / f)}  {f}")
            print(lines[-1], flush=True)
        print(f"# {name}: {time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)
    if args.out is not None:
        args.out.write_text("".join(f"{line}\n" for line in lines))
    if args.keep is None:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
