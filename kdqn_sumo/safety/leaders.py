"""Who follows whom, and a hypothesis capped by IDM behind its leader (issue 30, item 2).

SUMO's HDVs drive IDM (``scenarios/*.rou.xml``: carFollowModel="IDM", the parameters of
:class:`~kdqn_sumo.world.idm.IdmConfig`): one closing on a queue brakes. The inspector's
prediction (:mod:`kdqn_sumo.safety.prediction`) adds, for an HDV with a vehicle ahead in its
lane, its hypotheses capped by IDM's interaction with that leader; this module finds the leaders
and computes the capped profiles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from kdqn_sumo.safety.planner import ring_lane_of
from kdqn_sumo.world.geometry import TWO_PI, RoundaboutGeometry
from kdqn_sumo.world.idm import IdmConfig
from kdqn_sumo.world.records import Road, VehicleState


def leaders(
    nbs: Sequence[VehicleState], geometry: RoundaboutGeometry, reach: float
) -> dict[int, tuple[int, float]]:
    """The vehicle ahead of each neighbour in its lane, among the others: ``{follower index:
    (leader index, bumper-to-bumper gap [m])}`` for gaps up to ``reach``.

    On the ring, the nearest vehicle ahead counter-clockwise on the same ring lane (arc length at
    the lane's radius); on an entrance or an exit arm, the nearest one ahead on the same arm and
    lane (towards the ring on an entrance, away from it on an exit), along the arm. Vehicles
    on different parts do not lead each other (an HDV entering the ring yields at its line by
    SUMO's junction model, which this does not predict).
    """
    out: dict[int, tuple[int, float]] = {}
    if reach <= 0.0 or len(nbs) < 2:
        return out
    lanes: dict[tuple, list[tuple[float, int]]] = {}  # lane -> (position along it, index)
    for i, n in enumerate(nbs):
        if n.road is Road.RING:
            lane = ring_lane_of(n, geometry)
            # [m] counter-clockwise from the +x axis, at the lane's radius
            pos = (math.atan2(n.y, n.x) % TWO_PI) * geometry.lane_radius(lane)
            key: tuple = (Road.RING, lane)
        elif n.arm is not None:
            ax = geometry.arm_angle(n.arm)
            along = n.x * math.cos(ax) + n.y * math.sin(ax)  # [m] out along the arm's axis
            pos = -along if n.road is Road.APPROACH else along  # increasing in travel
            key = (n.road, n.arm, n.lane_index)
        else:
            continue
        lanes.setdefault(key, []).append((pos, i))
    for key, members in lanes.items():
        if len(members) < 2:
            continue
        members.sort()
        ring = key[0] is Road.RING
        circumference = TWO_PI * geometry.lane_radius(key[1]) if ring else math.inf
        for m, (pos, i) in enumerate(members):
            if m + 1 < len(members):
                ahead_pos, j = members[m + 1]
                ahead = ahead_pos - pos
            elif ring:  # the first of the lane, round the ring
                ahead_pos, j = members[0]
                ahead = ahead_pos + circumference - pos
            else:
                continue
            gap = ahead - 0.5 * (nbs[i].length + nbs[j].length)
            if ahead > 0.0 and gap <= reach:
                out[i] = (j, gap)
    return out


def behind_leaders(
    s: np.ndarray,
    v: np.ndarray,
    accel: np.ndarray,
    v_end: np.ndarray,
    gap0: np.ndarray,
    v_lead: np.ndarray,
    t: np.ndarray,
    idm: IdmConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hypotheses (R rows of :func:`speed_profile` at the instants ``t`` (K,): start speed
    ``v[:, 0]``, ``accel`` held until ``v_end``) capped by IDM behind a leader that keeps its
    speed ``v_lead``, ``gap0`` [m] ahead at t = 0. The hypothesis keeps its own free-road
    behaviour; the leader adds IDM's interaction term (eqs. 26-27): at each step between two
    instants the acceleration is the hypothesis' own or ``a_max (1 - (h* / gap)^2)``, whichever
    is lower (so it binds only inside the desired gap h*), held over the step, up to the
    hypothesis' end speed (its own acceleration) or a stop (braking). A row it never binds is
    returned as given. Returns (s, v), each (R, K), and whether it bound each row (R,)."""
    s_out, v_out = s.copy(), v.copy()
    bound = np.zeros(len(s), dtype=bool)
    times = [float(x) for x in t]
    for r in range(len(s)):  # a few rows, 16 steps: plain floats beat numpy's per-call cost
        capped = _capped(
            float(v[r, 0]), float(accel[r]), float(v_end[r]), float(gap0[r]),
            float(v_lead[r]), times, idm,
        )  # fmt: skip
        if capped is not None:
            bound[r] = True
            s_out[r], v_out[r] = capped
    return s_out, v_out, bound


def can_bind(
    v0: float, accel: float, v_end: float, gap0: float, v_lead: float, horizon: float,
    idm: IdmConfig,
) -> bool:  # fmt: skip
    """Whether IDM's interaction with the leader can bind anywhere within ``horizon`` [s]: a
    bound of the gap from below against the largest desired gap h*, both at the hypothesis'
    highest speed (False: the capped hypothesis is the hypothesis)."""
    v_hi = max(v0, v_end if accel > 0.0 else v0, 0.0)
    closing = max(0.0, v_hi - v_lead)
    h_star = idm.min_gap + v_hi * idm.time_gap + v_hi * closing / _root(idm)
    return gap0 - closing * horizon < h_star


def _root(idm: IdmConfig) -> float:
    return 2.0 * math.sqrt(idm.a_max * idm.comfortable_decel)


def _capped(
    v0: float, accel: float, v_end: float, gap0: float, v_lead: float, t: list[float],
    idm: IdmConfig,
) -> tuple[list[float], list[float]] | None:  # fmt: skip
    """One row of :func:`behind_leaders`: (s, v) at ``t``, or None if the cap never binds."""
    a_max, s0, tg, root = idm.a_max, idm.min_gap, idm.time_gap, _root(idm)
    floor = -idm.emergency_decel
    sk, vk, bound = 0.0, v0, False
    s_out, v_out = [0.0], [v0]
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        moving = (accel > 0.0 and vk < v_end) or (accel < 0.0 and vk > v_end)
        own = accel if moving else 0.0
        gap = max(gap0 + v_lead * t[k - 1] - sk, 1e-3)
        h_star = max(s0, s0 + vk * tg + vk * (vk - v_lead) / root)
        a_idm = min(max(a_max * (1.0 - (h_star / gap) ** 2), floor), a_max)
        if a_idm < own:
            a, limit, bound = a_idm, (0.0 if a_idm < 0.0 else math.inf), True
        else:
            a, limit = own, (v_end if moving else math.inf)
        v_raw = vk + a * dt
        if (a > 0.0 and v_raw > limit) or (a < 0.0 and v_raw < limit):
            t_r = min(max((limit - vk) / a, 0.0), dt)  # reaches its limit within the step
            sk += vk * t_r + 0.5 * a * t_r * t_r + limit * (dt - t_r)
            vk = limit
        else:
            sk += vk * dt + 0.5 * a * dt * dt
            vk = v_raw
        s_out.append(sk)
        v_out.append(vk)
    return (s_out, v_out) if bound else None


__all__ = ["behind_leaders", "can_bind", "leaders"]
