"""Issue 14's holes, each as the held-out SUMO episode in which it showed: always-FASTER with
the whole safety layer (planner, inspector T_n = 8, MPC), episode ``e`` of run seed 500000 reset
with ``episode_seed(500000, e, held_out=True)``, the episodes of ``results/conflicts``.

Every episode here ended in a collision with the layer of commit edc8b66 (the classification in
``results/conflicts/README.md``) and must now end without one, and at the outlet:

* hard 212, 480, 551: the late exit from the inner lane. The ego, slowed behind a vehicle that
  goes on round the ring, reached the end of the inner lane at walking speed and crept across
  the outer lane in IDM following; an HDV on the outer lane (SUMO's major road there) ran into
  it. Closed by the yield line at the end of the inner lane (the ego waits there, as SUMO's HDVs
  wait inside the junction) and by the MPC no longer braking for ring vehicles past the ego's
  exit (``PathSpec.leave_s``).
* hard 932: the MPC braked for a slow vehicle on the inner lane beyond the exit (its ring path
  went on round) while the inspector, which predicts the exit, had judged the crossing clear at
  speed; the HDV on the outer lane caught up in the crossing.
* hard 968 (the ego as SUMO's collider) and normal 87, 380: on the approach, the layer counted
  on the IDM's 9 m/s^2 to stop at the yield line; the controller brakes at 6, and the ego slid
  into the ring slowly in front of a circulating HDV. Closed by ``ego_brake_max``: a stop at the
  line is planned only with the braking the controller delivers, otherwise the ego goes on.
* normal 197, 835: the same entry, other arms.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from kdqn_sumo.env import FASTER, RoundaboutEnv
from kdqn_sumo.learning.learner import episode_seed

RUN_SEED = 500000
EPISODES = [
    ("hard", 212), ("hard", 480), ("hard", 551), ("hard", 932), ("hard", 968),
    ("normal", 87), ("normal", 197), ("normal", 380), ("normal", 835),
]  # fmt: skip


def _arrives_without_collision(
    mode: str, run_seed: int, episode: int, act: Callable[[], int] = lambda: FASTER
) -> None:
    """Held-out ``episode`` of ``run_seed`` with the whole layer, the actions from ``act``:
    no collision, and the ego at its outlet."""
    env = RoundaboutEnv(mode=mode)
    try:
        env.reset(seed=episode_seed(run_seed, episode, held_out=True))
        done, info = False, {}
        while not done:
            _, _, terminated, truncated, info = env.step(act())
            done = terminated or truncated
        assert not info["collision"], (info["collision_role"], info["collision_lane"])
        assert info["end_reason"] == "arrived", info["end_reason"]
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize(("mode", "episode"), EPISODES, ids=[f"{m}-{e}" for m, e in EPISODES])
def test_the_held_out_collision_is_gone(mode: str, episode: int) -> None:
    _arrives_without_collision(mode, RUN_SEED, episode)


# The floors' always-FASTER, normal mode, run seed 0, held-out episode 82 (at a623a06 and before,
# the ego as SUMO's collider): from its right approach lane at 18 m/s, the ego merged into the
# outer lane just behind an HDV at 24 m/s, which slowed to 20 m/s; the ego's front met its rear in
# the entry's curve. The prediction now also has a ring HDV faster than the HDVs' desired speed
# slowing to it.
@pytest.mark.slow
def test_merging_behind_a_slowing_hdv_no_longer_collides() -> None:
    _arrives_without_collision("normal", 0, 82)


# The random policy's collider episodes: their actions are the draws of
# ``np.random.default_rng(500000)`` after those the episodes before them took (results/conflicts).
# * hard 457 (at commit e6ccf16: 13,330 draws before it): SLOWER to 0 m/s 6.3 m before the
#   yield line at 5 m/s; the MPC kept its distance from a vehicle behind in the other approach
#   lane and accelerated, the ego could no longer stop at the line and entered in front of an
#   HDV circulating on the outer lane (the ego as SUMO's collider). A vehicle behind on the
#   ego's approach is no longer the MPC's neighbour.
# * normal 833 (at commit b906469: 17,041 draws before it): the ego, entering the inner lane
#   from the left approach lane, followed an HDV on the inner lane whose outlet was the next
#   one; just past the junction that HDV changed to the outer lane (SUMO's strategic change:
#   its HDVs leave from the outer lane) across the ego's entry curve, and the ego's front met its
#   side. The prediction now has such an HDV change lanes as well (``exit_change_reach_deg``).
RANDOM_COLLIDERS = [("hard", 457, 13330), ("normal", 833, 17041)]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("mode", "episode", "draws_before"),
    RANDOM_COLLIDERS,
    ids=[f"{m}-{e}" for m, e, _ in RANDOM_COLLIDERS],
)
def test_the_random_policys_collider_episodes_are_gone(
    mode: str, episode: int, draws_before: int
) -> None:
    import numpy as np

    rng = np.random.default_rng(RUN_SEED)
    rng.integers(5, size=draws_before)
    _arrives_without_collision(mode, RUN_SEED, episode, lambda: int(rng.integers(5)))
