"""Validation during training (``train --eval-every K``): the greedy policy on validation seeds,
a score, the best checkpoint so far and a patience counter for stopping early (not before a
minimum number of training steps, ``--min-steps``).

**Seeds.** A validation episode is a third kind of episode beside training episodes
(``episode_seed(s, e)`` in [0, 2^30)) and held-out ones (``episode_seed(s, e, held_out=True)``
in [2^30, 2^31)). Those two ranges fill SUMO's 31-bit ``--seed`` and every committed result
depends on them, so validation seeds cannot get a range of their own: :func:`validation_seed`
draws from another SeedSequence stream, ``SeedSequence([s, e, 2])`` folded into [0, 2^31), and
draws again (``SeedSequence([s, e, 2, k])``, k = 1, 2, ...) while the value is one of
:func:`reserved_seeds`: every training and held-out seed of run seeds 0..9, episodes 0..9,999.

What is guaranteed: for *any* (s, e), ``validation_seed(s, e)`` is none of those 200,000 seeds,
so validation never replays a training episode nor an evaluation episode of a run with seed
0..9 and fewer than 10,000 episodes (every run this project has made). For larger run seeds or
episode indices it is not exact: a validation seed equals a given other seed with probability
2^-31 (one in two billion). Validation seeds are fixed per (s, e): validation ``i`` of a run is
always the same traffic, at every validation of the run.

**Score** (``--select-by``): ``reward``, the mean episode reward; or ``speed``, the mean of the
episodes' ``avg_speed_mps`` with a collided episode counted as 0 m/s (a policy cannot buy speed
with crashes). A validation improves on the best when its score is strictly greater.

**Reproducibility.** A validation runs between two training episodes, in the training process
and on the training env (libsumo holds one simulation per process; every training episode is
reset with its own seed). It draws nothing from the agent's generator and restores the global
RNG states (torch, numpy, ``random``) and the networks' train/eval modes afterwards, so the
training episodes are those of a run without validation (a test holds it).

Imports: numpy and the package's helpers at the top; the learner (torch) inside the functions
that run episodes, so that ``kdqn-sumo train``'s parser needs neither.
"""

from __future__ import annotations

import functools
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_text

SELECT_BY = ("reward", "speed")
VALIDATION_STREAM = 2  # the SeedSequence's third word: 0 training, 1 held-out, 2 validation
RESERVED_RUN_SEEDS = 10  # run seeds 0..9 ...
RESERVED_EPISODES = 10_000  # ... episodes 0..9,999: the seeds a validation seed never takes
SEED_MASK = (1 << 31) - 1  # SUMO's --seed is a 31-bit int
VALIDATION_COLUMNS = (
    "episode",  # training episodes done when the validation ran
    "steps",  # training environment steps done then
    "score",  # the --select-by score
    "mean_speed_mps",  # mean avg_speed_mps of the validation episodes (collisions as they are)
    "collision_rate",  # fraction of validation episodes with a collision
    "arrival_rate",  # fraction of validation episodes that arrived
    "mean_reward",  # mean episode reward
    "best",  # 1 if this validation set a new best score (best.pt was written)
)


@dataclass(frozen=True)
class ValidationConfig:
    """``train --eval-every K --validation-episodes V --select-by S --patience P``."""

    eval_every: int  # [episodes] of training between two validations (>= 1)
    episodes: int = 20  # validation episodes 0..V-1 of the run seed, each time the same
    select_by: str = "reward"  # SELECT_BY
    patience: int = 0  # stop after P validations in a row without a new best (0: never)
    min_steps: int = 0  # [environment steps] of training before the patience may stop it

    def __post_init__(self) -> None:
        if self.eval_every < 1 or self.episodes < 1 or self.patience < 0 or self.min_steps < 0:
            raise ValueError("eval_every and episodes must be >= 1, patience and min_steps >= 0")
        if self.select_by not in SELECT_BY:
            raise ValueError(f"select_by must be one of {SELECT_BY}, got {self.select_by!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "eval_every": self.eval_every,
            "episodes": self.episodes,
            "select_by": self.select_by,
            "patience": self.patience,
            "min_steps": self.min_steps,
        }


# ------------------------------------------------------------------------------------------------
# Seeds


@functools.cache
def reserved_seeds() -> frozenset[int]:
    """Every training and held-out episode seed of run seeds 0..9, episodes 0..9,999 (computed
    once per process, on first use: about 2 s)."""
    from kdqn_sumo.learning.learner import episode_seed

    return frozenset(
        episode_seed(s, e, held_out=h)
        for s in range(RESERVED_RUN_SEEDS)
        for e in range(RESERVED_EPISODES)
        for h in (False, True)
    )


def first_draw(run_seed: int, episode: int, attempt: int = 0) -> int:
    """The ``attempt``-th candidate of :func:`validation_seed` (before the rejection)."""
    words = [int(run_seed), int(episode), VALIDATION_STREAM] + ([attempt] if attempt else [])
    ss = np.random.SeedSequence(words)
    return int(ss.generate_state(1, dtype=np.uint32)[0]) & SEED_MASK


def validation_seed(run_seed: int, episode: int) -> int:
    """Environment seed of validation episode ``episode`` of run seed ``run_seed``: in
    [0, 2^31), never a training or held-out seed of run seeds 0..9, episodes 0..9,999 (see the
    module's docstring for what holds beyond)."""
    reserved = reserved_seeds()
    attempt = 0
    while (seed := first_draw(run_seed, episode, attempt)) in reserved:
        attempt += 1
    return seed


# ------------------------------------------------------------------------------------------------
# Scores


def summarize(rows: Sequence[dict[str, Any]], select_by: str) -> dict[str, float]:
    """The validation's figures (VALIDATION_COLUMNS' score .. mean_reward) from its rows."""
    reward = [float(r["reward"]) for r in rows]
    speed = [float(r["avg_speed_mps"]) for r in rows]
    collided = [int(r["collision"]) for r in rows]
    speed_or_zero = [0.0 if c else v for v, c in zip(speed, collided, strict=True)]
    out = {
        "mean_speed_mps": float(np.mean(speed)),
        "collision_rate": float(np.mean(collided)),
        "arrival_rate": float(np.mean([int(r["arrived"]) for r in rows])),
        "mean_reward": float(np.mean(reward)),
    }
    score = out["mean_reward"] if select_by == "reward" else float(np.mean(speed_or_zero))
    return {"score": score, **out}


# ------------------------------------------------------------------------------------------------
# Running a validation


class GreedyView:
    """The greedy policy of a training agent, for :func:`learner.run_episode`: the agent's
    Q-values (DQN family) or action probabilities (PPO, A2C, ACKTR) as the action inspector's
    preferences, their argmax as the action; nothing is drawn from the agent's generator."""

    def __init__(self, agent: Any) -> None:
        if hasattr(agent, "q_net"):  # DQNAgent
            self.module = agent.q_net
            self.q_values: Callable[[np.ndarray], np.ndarray] = agent.q_values
        else:  # OnPolicyAgent
            from kdqn_sumo.learning.baselines import GreedyActorCritic

            modes = _modes(agent.policy)
            self.module = agent.policy
            self.q_values = GreedyActorCritic(agent.policy, agent.n_actions, {}).q_values
            _restore_modes(modes)  # GreedyActorCritic switches the policy to eval mode

    def select_action(self, q: np.ndarray) -> int:
        return int(np.argmax(q))

    def act(self, obs: np.ndarray) -> int:
        return self.select_action(self.q_values(obs))


def _modes(module: Any) -> list[tuple[Any, bool]]:
    return [(m, m.training) for m in module.modules()]


def _restore_modes(modes: list[tuple[Any, bool]]) -> None:
    for m, training in modes:
        m.training = training


class Validator:
    """The validations of one training run: when they are due, running one, the best score and
    the patience counter; its state goes into every checkpoint (a resumed run continues it)."""

    def __init__(self, cfg: ValidationConfig, run_seed: int, algo: str, mode: str) -> None:
        self.cfg = cfg
        self.run_seed, self.algo, self.mode = int(run_seed), algo, mode
        self.rows: list[dict[str, Any]] = []  # one per validation, VALIDATION_COLUMNS
        self.best_score: float | None = None
        self.best_episode: int | None = None
        self.since_best = 0  # validations in a row without a new best
        self.stopped = False  # the patience ran out: training is over

    # -- state ----------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        return {
            "config": self.cfg.to_dict(),
            "rows": [dict(r) for r in self.rows],
            "best_score": self.best_score,
            "best_episode": self.best_episode,
            "since_best": self.since_best,
            "stopped": self.stopped,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rows = [dict(r) for r in state["rows"]]
        self.best_score = None if state["best_score"] is None else float(state["best_score"])
        self.best_episode = None if state["best_episode"] is None else int(state["best_episode"])
        self.since_best = int(state["since_best"])
        self.stopped = bool(state["stopped"])

    # -- running --------------------------------------------------------------------------------

    def due(self, done: int) -> bool:
        """A validation is due after ``done`` training episodes (and has not run yet)."""
        last = int(self.rows[-1]["episode"]) if self.rows else 0
        return not self.stopped and done > last and done % self.cfg.eval_every == 0

    def run(
        self, env: Any, agent: Any, done: int, stop: Callable[[], bool] = lambda: False
    ) -> dict[str, Any] | None:
        """Validate ``agent`` after ``done`` training episodes: its row, or None if ``stop()``
        is true between two validation episodes (nothing is recorded then: a resumed run
        validates again, with the same agent, so with the same result)."""
        from kdqn_sumo.learning.learner import run_episode
        from kdqn_sumo.world.metrics import EpisodeRecorder

        policy = GreedyView(agent)
        modes = _modes(policy.module)
        saved = _rng_states()
        try:
            rows = []
            for i in range(self.cfg.episodes):
                rec = EpisodeRecorder(
                    algo=self.algo, mode=self.mode, seed=self.run_seed, episode=i,
                    phase="validation",
                )  # fmt: skip
                seed = validation_seed(self.run_seed, i)
                rows.append(run_episode(env, policy, seed=seed, recorder=rec))
                if i + 1 < self.cfg.episodes and stop():
                    return None
        finally:
            _restore_rng_states(saved)
            _restore_modes(modes)
        figures = summarize(rows, self.cfg.select_by)
        better = self.best_score is None or figures["score"] > self.best_score
        if better:
            self.best_score, self.best_episode, self.since_best = figures["score"], done, 0
        else:
            self.since_best += 1
        self.stopped = (
            0 < self.cfg.patience <= self.since_best and agent.env_steps >= self.cfg.min_steps
        )
        row = {"episode": done, "steps": int(agent.env_steps), **figures, "best": int(better)}
        self.rows.append(row)
        return row

    def write_csv(self, path: Any) -> None:
        """``validation.csv``, atomically: a header and one line per validation."""
        lines = [",".join(VALIDATION_COLUMNS)]
        for r in self.rows:
            lines.append(",".join(_cell(r[c]) for c in VALIDATION_COLUMNS))
        atomic_write_text(path, "\n".join(lines) + "\n")

    def summary(self) -> str:
        if self.best_score is None:
            return "no validation yet"
        text = (
            f"best validation {self.cfg.select_by} {self.best_score:.3f} after "
            f"{self.best_episode} episodes ({len(self.rows)} validations)"
        )
        if self.stopped:
            text += f"; stopped early: {self.cfg.patience} validations in a row without a new best"
            if self.cfg.min_steps:
                text += f" (after at least {self.cfg.min_steps} steps)"
        return text


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return repr(round(value, 6)) if math.isfinite(value) else ""
    return str(value)


def _rng_states() -> tuple[Any, ...]:
    import torch

    return torch.get_rng_state(), np.random.get_state(), random.getstate()


def _restore_rng_states(saved: tuple[Any, ...]) -> None:
    import torch

    torch_state, numpy_state, python_state = saved
    torch.set_rng_state(torch_state)
    np.random.set_state(numpy_state)
    random.setstate(python_state)


def check_resumable(saved: dict[str, Any] | None, cfg: ValidationConfig | None, path: Any) -> None:
    """``--resume`` must ask for the validation the checkpoint was trained with (or none).

    Raises:
        UserError: one line naming the checkpoint's setting and the command's.
    """
    was = None if saved is None else saved.get("config")
    if was is not None:
        was = {"min_steps": 0, **was}  # checkpoints from before --min-steps have no such key
    now = None if cfg is None else cfg.to_dict()
    if was == now:
        return

    def flags(d: dict[str, Any] | None) -> str:
        if d is None:
            return "no --eval-every"
        return (
            f"--eval-every {d['eval_every']} --validation-episodes {d['episodes']} "
            f"--select-by {d['select_by']} --patience {d['patience']} "
            f"--min-steps {d['min_steps']}"
        )

    raise UserError(f"{path} was trained with {flags(was)}, the command asks for {flags(now)}")
