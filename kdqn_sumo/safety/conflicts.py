"""Which predicted overlaps count (paper Alg. 2 lines 4-9): :func:`classify_pair` decides, for
one candidate action of the ego and one neighbour, whether their first overlap makes the action
SAFE, LEADER (a vehicle ahead in the ego's lane: follow it with IDM) or UNSAFE, and why. An HDV
that would end up behind the ego may brake for it with IDM up to MOBIL's b_safe. Pure, no SUMO;
the inspector and the IDM-following command both judge their predictions with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.prediction import Scene
from kdqn_sumo.world.idm import idm_acceleration
from kdqn_sumo.world.records import VehicleState

STANDING_SPEED = 0.1  # [m/s] an HDV this slow is standing: IDM's braking asks nothing of it
_STANDING = STANDING_SPEED  # (the name this module's functions read)


class Status(StrEnum):
    """Outcome of the overlap test of one candidate action (Alg. 2 lines 3-10)."""

    SAFE = "safe"  # no overlap within T_n: execute
    LEADER = "leader"  # only overlaps with vehicles ahead in the same lane: follow with IDM
    UNSAFE = "unsafe"  # any other overlap: replace with the next action of P_t


def _follower_brakes_in_time(
    scene: Scene,
    a: int,
    j: int,
    nb: VehicleState,
    ego: VehicleState,
    follower: np.ndarray,
    cfg: InspectorConfig,
) -> bool:
    """Whether HDV row ``j``, behind the ego in its lane at the instants ``follower`` (K,), can
    keep clear of ego candidate ``a`` by braking with IDM (eq. 26, the HDV rule of Sec. IV-A)
    no harder than ``follower_max_decel`` and keep ``follower_min_gap`` (MOBIL's safety
    criterion).

    The HDV is integrated along the sampled instants: while behind the ego, IDM towards the
    row's final speed with the ego as leader; otherwise the row's own speed profile (recovering
    it by free-road IDM after braking).
    """
    # (plain floats: the loop is scalar)
    t = scene.t.tolist()
    gap0 = (scene.dist[a, j] - 0.5 * (ego.length + nb.length)).tolist()  # (K,) as predicted
    v_ego, v_row, follower = scene.v_ego[a].tolist(), scene.v_nb[j].tolist(), follower.tolist()
    v_des = max(v_row[-1], 0.1)
    v, lag = v_row[0], 0.0  # speed, and metres behind the row's prediction
    n = len(t)
    for k in range(n):
        gap = gap0[k] + lag
        if k + 1 < n:
            h = t[k + 1] - t[k]
            acc = (v_row[k + 1] - v_row[k]) / h
        else:
            h, acc = 0.0, 0.0
        v_idm = None  # the desired speed of this step's IDM, if IDM drives it
        if follower[k]:
            if gap < cfg.follower_min_gap:
                return False
            v_idm = v_des
            acc = idm_acceleration(v, v_des, gap, v_ego[k], cfg.idm)
            if acc < -cfg.follower_max_decel and v > _STANDING:
                return False  # (a standing HDV does not brake: it stays, as IDM's gap wants)
        elif v < v_row[k] - 1e-6:
            v_idm = max(v_row[k], 0.1)
            acc = idm_acceleration(v, v_idm, None, None, cfg.idm)
        if h > 0.0:
            v_next = max(v + acc * h, 0.0)
            if v_idm is not None and v <= v_idm < v_next:
                # IDM approaches its desired speed from below and never passes it; a step of
                # 0.25 s would (a standing HDV's v_des is 0.1 m/s), and the free-road term past
                # it then brakes at the emergency rate: an HDV staying behind the ego would
                # count as one that cannot brake for it.
                v_next = v_idm
            lag += 0.5 * (v_row[k] + v_row[k + 1]) * h - 0.5 * (v + v_next) * h
            v = v_next
    # Still closing at the end: could it match the ego's speed in the remaining gap?
    dv = v - v_ego[-1]
    if follower[-1] and dv > 0.0:
        gap = gap0[-1] + lag - cfg.follower_min_gap
        return dv * dv / (2.0 * max(gap, 0.1)) <= cfg.follower_max_decel
    return True


@dataclass(frozen=True, slots=True)
class PairResult:
    status: Status
    first_k: int  # first instant of the conflict that counts (-1 if none)
    kind: str


def classify_pair(
    scene: Scene,
    a: int,
    j: int,
    nb: VehicleState,
    ego: VehicleState,
    lane_keeping: bool,
    cfg: InspectorConfig,
) -> PairResult:
    """Alg. 2 lines 4-9 for one candidate and one neighbour, decided at their first overlap.

    * first overlap with the neighbour behind the ego in the ego's lane: SAFE if that HDV can
      brake for the ego (:func:`_follower_brakes_in_time`; its later overlaps are then artefacts
      of the constant-speed prediction driving it through the ego), else UNSAFE ("behind");
    * ahead in the same lane: LEADER for a lane-keeping action, else UNSAFE ("adjacent": the
      ego changed into its lane);
    * otherwise UNSAFE: "adjacent" (the other ring lane, or a lane change) or "crossing"
      (merge or diverge);
    * no overlap: SAFE, unless an HDV behind is still closing too fast at the horizon's end
      (``Scene.tail``): UNSAFE ("behind").
    """
    ov = scene.overlap[a, j]
    k = int(np.argmax(ov))
    if not ov[k]:  # no overlap
        if scene.tail[a, j]:
            return PairResult(Status.UNSAFE, len(scene.t) - 1, "behind")
        return PairResult(Status.SAFE, -1, "")
    code_e, code_n = int(scene.ego_code[a, k]), int(scene.nb_code[j, k])
    same_k = code_e == code_n and code_e >= 0
    if same_k and not scene.lon[a, j, k] > 0.0:
        same = (scene.ego_code[a] == scene.nb_code[j]) & (scene.ego_code[a] >= 0)
        behind = same & ~(scene.lon[a, j] > 0.0)
        if _follower_brakes_in_time(scene, a, j, nb, ego, behind, cfg):
            return PairResult(Status.SAFE, -1, "")
        return PairResult(Status.UNSAFE, k, "behind")
    if same_k:
        if lane_keeping:
            return PairResult(Status.LEADER, k, "leader")
        return PairResult(Status.UNSAFE, k, "adjacent")
    both_ring = 100 <= code_e < 200 and 100 <= code_n < 200
    kind = "adjacent" if (both_ring or not lane_keeping) else "crossing"
    return PairResult(Status.UNSAFE, k, kind)


__all__ = ["STANDING_SPEED", "PairResult", "Status", "classify_pair"]
