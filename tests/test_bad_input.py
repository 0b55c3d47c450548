"""The bad-input matrix: every command, every file argument missing / empty / truncated / of the
wrong kind, numbers out of range, unwritable paths and directories, checkpoints of the wrong
algorithm or environment. Each case must end with exit status 2, one line on stderr that names
the argument, no traceback, and nothing written.

Checkpoints come from two tiny CartPole runs (a few hundred steps); everything else is made by
hand in the test folder. ``/proc`` serves as the unwritable place: the tests run as root here,
for whom a read-only mode bit is no obstacle.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from kdqn_sumo.cli import main as cli_main

UNWRITABLE = "/proc/kdqn_sumo_test"  # nothing can be created under /proc, even by root


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    """Every file and folder under ``root``, with each file's size and modification time."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.stat()
            # a folder's own mtime moves when a probe file comes and goes: not a write
            stamp = (st.st_size, st.st_mtime_ns) if p.is_file() else (-1, 0)
            out[str(p.relative_to(root))] = stamp
    return out


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """The inputs of the matrix, made once: good and broken checkpoints, configs, CSVs."""
    d = tmp_path_factory.mktemp("inputs")
    fast = '{"learning_starts": 20, "buffer_size": 200}'
    code = cli_main(
        ["train", "--algo", "dqn", "--env", "CartPole-v1", "--episodes", "1",
         "--out", str(d / "dqn"), "--config", fast]
    )  # fmt: skip
    assert code == 0
    ckpt = (d / "dqn" / "checkpoint.pt").read_bytes()
    f = {
        "ckpt": d / "dqn" / "checkpoint.pt",
        "run_dqn": d / "dqn",
        "truncated_ckpt": d / "truncated.pt",
        "empty": d / "empty.json",
        "foreign_ckpt": d / "foreign.pt",
        "text": d / "notes.txt",
        "binary": d / "binary.bin",
        "truncated_json": d / "truncated.json",
        "list_json": d / "list.json",
        "csv": d / "dqn" / "episodes.csv",
        "empty_dir": d / "empty_dir",
        "plain_file": d / "plain_file",
        "toml_bad": d / "bad.toml",
        "spec_json": d / "spec.json",
        "spec": d / "good.toml",
        "xml_truncated": d / "truncated.rou.xml",
    }
    f["truncated_ckpt"].write_bytes(ckpt[: len(ckpt) // 3])
    f["empty"].write_text("")
    torch.save({"weights": torch.zeros(2)}, f["foreign_ckpt"])
    f["text"].write_text("not a checkpoint\n")
    f["binary"].write_bytes(bytes(range(256)) * 4)
    f["truncated_json"].write_text('{"lr": 1e-3, "kan": {"grid_')
    f["list_json"].write_text("[1, 2, 3]")
    f["empty_dir"].mkdir()
    f["plain_file"].write_text("x")
    f["toml_bad"].write_text('kind = "run"\n[grid\npolicy = [')
    f["spec_json"].write_text('{"kind": "run"}')
    f["spec"].write_text('kind = "run"\nepisodes = 1\n[grid]\npolicy = ["idle"]\n')
    f["xml_truncated"].write_text("<routes><vehicle id='x'")
    return f


TRAIN = ("train", "--algo", "dqn", "--env", "CartPole-v1", "--episodes", "1")
TRAIN_RA = ("train", "--algo", "dqn", "--episodes", "1")  # the roundabout
RUN = ("run", "--episodes", "1", "--no-progress")
EVAL = ("eval", "--episodes", "1")

# (id, argv with {placeholders}, what the line must name). {out} is a fresh folder in the test's
# tmp_path; {f:key} a file of the `files` fixture.
CASES: list[tuple[str, tuple[str, ...], str]] = [
    # train: --config
    ("train-config-missing", (*TRAIN, "--out", "{out}", "--config", "{tmp}/no.json"), "--config"),
    ("train-config-empty", (*TRAIN, "--out", "{out}", "--config", "{f:empty}"), "--config"),
    (
        "train-config-truncated",
        (*TRAIN, "--out", "{out}", "--config", "{f:truncated_json}"),
        "--config",
    ),
    ("train-config-list", (*TRAIN, "--out", "{out}", "--config", "{f:list_json}"), "--config"),
    ("train-config-dir", (*TRAIN, "--out", "{out}", "--config", "{f:empty_dir}"), "--config"),
    ("train-config-binary", (*TRAIN, "--out", "{out}", "--config", "{f:binary}"), "--config"),
    ("train-config-inline-bad", (*TRAIN, "--out", "{out}", "--config", '{"lr": '), "--config"),
    (
        "train-config-unknown-key",
        (*TRAIN, "--out", "{out}", "--config", '{"learning_rate": 1}'),
        "--config: LearnerConfig: unknown key(s) learning_rate",
    ),
    (
        "train-config-wrong-type",
        (*TRAIN, "--out", "{out}", "--config", '{"lr": "fast"}'),
        "lr: expected a number",
    ),
    (
        "train-config-nested-type",
        (*TRAIN, "--out", "{out}", "--config", '{"kan": {"grid_size": "8"}}'),
        "grid_size",
    ),
    ("train-config-out-of-range", (*TRAIN, "--out", "{out}", "--config", '{"gamma": 2}'), "gamma"),
    (
        "train-config-ppo-key",
        (
            "train",
            "--algo",
            "ppo",
            "--env",
            "CartPole-v1",
            "--out",
            "{out}",
            "--config",
            '{"n_steps": -4}',
        ),
        "n_steps",
    ),
    # train: environment, numbers, choices
    ("train-env-unknown", (*TRAIN, "--out", "{out}", "--env", "NoSuchEnv-v0"), "NoSuchEnv-v0"),
    (
        "train-env-continuous",
        ("train", "--algo", "dqn", "--env", "Pendulum-v1", "--out", "{out}"),
        "Discrete",
    ),
    ("train-episodes-negative", (*TRAIN, "--out", "{out}", "--episodes", "-1"), "--episodes"),
    ("train-episodes-text", (*TRAIN, "--out", "{out}", "--episodes", "many"), "--episodes"),
    ("train-seed-negative", (*TRAIN, "--out", "{out}", "--seed", "-1"), "--seed"),
    (
        "train-checkpoint-every-zero",
        (*TRAIN, "--out", "{out}", "--checkpoint-every", "0"),
        "--checkpoint-every",
    ),
    ("train-threads-zero", (*TRAIN, "--out", "{out}", "--threads", "0"), "--threads"),
    ("train-horizon-negative", (*TRAIN_RA, "--out", "{out}", "--horizon", "-1"), "--horizon"),
    ("train-algo-unknown", ("train", "--algo", "sac", "--out", "{out}"), "--algo"),
    ("train-preset-unknown", (*TRAIN, "--out", "{out}", "--preset", "fast"), "--preset fast"),
    ("train-mode-unknown", (*TRAIN_RA, "--out", "{out}", "--mode", "extreme"), "--mode"),
    ("train-mode-with-env", (*TRAIN, "--out", "{out}", "--mode", "hard"), "--mode"),
    # train: the run folder
    ("train-out-is-file", (*TRAIN, "--out", "{f:plain_file}"), "plain_file"),
    ("train-out-under-file", (*TRAIN, "--out", "{f:plain_file}/run"), "plain_file"),
    ("train-out-unwritable", (*TRAIN, "--out", UNWRITABLE), UNWRITABLE),
    ("train-out-holds-run", (*TRAIN, "--out", "{f:run_dqn}"), "already holds a run"),
    # train --resume: checkpoints
    ("train-resume-no-checkpoint", (*TRAIN, "--out", "{out}", "--resume"), "no checkpoint"),
    (
        "train-resume-wrong-algo",
        ("train", "--algo", "kdqn", "--env", "CartPole-v1", "--out", "{f:run_dqn}", "--resume"),
        "algo",
    ),
    ("train-resume-wrong-env", (*TRAIN_RA, "--out", "{f:run_dqn}", "--resume"), "env_id"),
    (
        "train-resume-with-config",
        (*TRAIN, "--out", "{f:run_dqn}", "--resume", "--config", "{}"),
        "--config",
    ),
    # eval
    (
        "eval-checkpoint-missing",
        (*EVAL, "--checkpoint", "{tmp}/no.pt", "--csv", "{tmp}/e.csv"),
        "no.pt",
    ),
    (
        "eval-checkpoint-empty",
        (*EVAL, "--checkpoint", "{f:empty}", "--csv", "{tmp}/e.csv"),
        "empty.json",
    ),
    (
        "eval-checkpoint-truncated",
        (*EVAL, "--checkpoint", "{f:truncated_ckpt}", "--csv", "{tmp}/e.csv"),
        "truncated.pt",
    ),
    (
        "eval-checkpoint-text",
        (*EVAL, "--checkpoint", "{f:text}", "--csv", "{tmp}/e.csv"),
        "notes.txt",
    ),
    (
        "eval-checkpoint-dir",
        (*EVAL, "--checkpoint", "{f:empty_dir}", "--csv", "{tmp}/e.csv"),
        "empty_dir",
    ),
    (
        "eval-checkpoint-foreign",
        (*EVAL, "--checkpoint", "{f:foreign_ckpt}", "--csv", "{tmp}/e.csv"),
        "not a kdqn_sumo checkpoint",
    ),
    (
        "eval-checkpoint-other-env",
        (*EVAL, "--checkpoint", "{f:ckpt}", "--mode", "normal", "--csv", "{tmp}/e.csv"),
        "does not fit the roundabout",
    ),
    ("eval-csv-dir", (*EVAL, "--checkpoint", "{f:ckpt}", "--csv", "{f:empty_dir}"), "empty_dir"),
    (
        "eval-csv-unwritable",
        (*EVAL, "--checkpoint", "{f:ckpt}", "--csv", f"{UNWRITABLE}.csv"),
        UNWRITABLE,
    ),
    (
        "eval-episodes-negative",
        ("eval", "--checkpoint", "{f:ckpt}", "--episodes", "-1", "--csv", "{tmp}/e.csv"),
        "--episodes",
    ),
    (
        "eval-seed-negative",
        (*EVAL, "--checkpoint", "{f:ckpt}", "--seed", "-2", "--csv", "{tmp}/e.csv"),
        "--seed",
    ),
    (
        "eval-mode-unknown",
        (*EVAL, "--checkpoint", "{f:ckpt}", "--mode", "extreme", "--csv", "{tmp}/e.csv"),
        "--mode",
    ),
    (
        "eval-resume-other-run",
        (*EVAL, "--checkpoint", "{f:ckpt}", "--resume", "--csv", "{f:csv}"),
        "--resume",
    ),
    (
        "eval-resume-not-csv",
        (*EVAL, "--checkpoint", "{f:ckpt}", "--resume", "--csv", "{f:binary}"),
        "--resume",
    ),
    # run
    ("run-policy-missing", (*RUN, "--policy", "{tmp}/no.pt", "--csv", "{tmp}/r.csv"), "policy"),
    (
        "run-policy-other-env",
        (*RUN, "--policy", "{f:ckpt}", "--csv", "{tmp}/r.csv"),
        "does not fit",
    ),
    (
        "run-policy-truncated",
        (*RUN, "--policy", "{f:truncated_ckpt}", "--csv", "{tmp}/r.csv"),
        "truncated.pt",
    ),
    ("run-policy-empty", (*RUN, "--policy", "{f:empty}", "--csv", "{tmp}/r.csv"), "empty.json"),
    ("run-policy-dir", (*RUN, "--policy", "{f:empty_dir}", "--csv", "{tmp}/r.csv"), "--policy"),
    (
        "run-policy-foreign",
        (*RUN, "--policy", "{f:foreign_ckpt}", "--csv", "{tmp}/r.csv"),
        "foreign.pt",
    ),
    (
        "run-episodes-negative",
        ("run", "--episodes", "-3", "--no-progress", "--csv", "{tmp}/r.csv"),
        "--episodes",
    ),
    (
        "run-episodes-fraction",
        ("run", "--episodes", "1.5", "--no-progress", "--csv", "{tmp}/r.csv"),
        "--episodes",
    ),
    ("run-seed-text", (*RUN, "--seed", "abc", "--csv", "{tmp}/r.csv"), "--seed"),
    ("run-horizon-negative", (*RUN, "--horizon", "-2", "--csv", "{tmp}/r.csv"), "horizon"),
    ("run-mode-unknown", (*RUN, "--mode", "extreme", "--csv", "{tmp}/r.csv"), "mode"),
    ("run-net-missing", (*RUN, "--net", "{tmp}/no.net.xml", "--csv", "{tmp}/r.csv"), "net"),
    ("run-net-empty", (*RUN, "--net", "{f:empty}", "--csv", "{tmp}/r.csv"), "empty.json"),
    (
        "run-net-wrong-kind",
        (*RUN, "--net", "{f:xml_truncated}", "--csv", "{tmp}/r.csv"),
        "truncated.rou.xml",
    ),
    (
        "run-route-missing",
        (*RUN, "--route-file", "{tmp}/no.rou.xml", "--csv", "{tmp}/r.csv"),
        "route-file",
    ),
    ("run-route-empty", (*RUN, "--route-file", "{f:empty}", "--csv", "{tmp}/r.csv"), "empty.json"),
    (
        "run-route-truncated",
        (*RUN, "--route-file", "{f:xml_truncated}", "--csv", "{tmp}/r.csv"),
        "truncated.rou.xml",
    ),
    ("run-csv-dir", (*RUN, "--csv", "{f:empty_dir}"), "empty_dir"),
    ("run-csv-unwritable", (*RUN, "--csv", f"{UNWRITABLE}.csv"), UNWRITABLE),
    (
        "run-sumo-output-file",
        (*RUN, "--csv", "{tmp}/r.csv", "--sumo-output", "{f:plain_file}"),
        "plain_file",
    ),
    (
        "run-gui-delay-negative",
        (*RUN, "--csv", "{tmp}/r.csv", "--gui", "--gui-delay", "-1"),
        "--gui-delay",
    ),
    (
        "run-resume-other-policy",
        (*RUN, "--policy", "idle", "--resume", "--csv", "{f:csv}"),
        "--resume",
    ),
    # report, study, render, net, bench
    ("report-dir-missing", ("report", "{tmp}/no_runs", "--out", "{out}"), "no_runs"),
    ("report-out-is-file", ("report", "{f:run_dqn}", "--out", "{f:plain_file}"), "plain_file"),
    ("study-spec-missing", ("study", "{tmp}/no.toml", "--out", "{out}"), "no.toml"),
    ("study-spec-empty", ("study", "{f:empty}", "--out", "{out}"), "empty.json"),
    ("study-spec-truncated", ("study", "{f:toml_bad}", "--out", "{out}"), "bad.toml"),
    ("study-spec-wrong-kind", ("study", "{f:spec_json}", "--out", "{out}"), "spec.json"),
    ("study-workers-zero", ("study", "{f:spec}", "--out", "{out}", "--workers", "0"), "--workers"),
    ("render-dir-missing", ("render", "{tmp}/no_output", "--out", "{tmp}/p.png"), "no_output"),
    ("render-dir-empty", ("render", "{f:empty_dir}", "--out", "{tmp}/p.png"), "empty_dir"),
    ("net-radius-negative", ("net", "--inner-radius", "-1", "--out", "{tmp}/n.net.xml"), "radius"),
    ("net-out-dir", ("net", "--out", "{f:empty_dir}"), "empty_dir"),
    ("bench-part-unknown", ("bench", "warp"), "invalid choice"),
    ("bench-json-dir", ("bench", "kan", "--json", "{f:empty_dir}"), "empty_dir"),
]


def _fill(arg: str, files: dict[str, Path], tmp: Path) -> str:
    if arg.startswith("{f:"):
        key, _, rest = arg[3:].partition("}")
        return str(files[key]) + rest
    return arg.replace("{out}", str(tmp / "out")).replace("{tmp}", str(tmp))


def test_the_matrix_is_large_enough() -> None:
    assert len(CASES) >= 40
    assert len({c[0] for c in CASES}) == len(CASES)
    commands = {c[1][0] for c in CASES}
    assert commands == {"train", "eval", "run", "report", "study", "render", "net", "bench"}


@pytest.mark.parametrize(("argv", "names"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    cli, tmp_path: Path, files: dict[str, Path], argv: tuple[str, ...], names: str
) -> None:
    inputs = files["ckpt"].parent.parent
    before_inputs, before_tmp = _tree(inputs), _tree(tmp_path)
    code, _, stderr = cli(*(_fill(a, files, tmp_path) for a in argv))
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    assert names in lines[0], lines[0]
    assert _tree(tmp_path) == before_tmp  # nothing written, not even an empty folder
    assert _tree(inputs) == before_inputs  # and no input touched
