"""The ego's low-level controllers besides the MPC (paper Sec. IV-C and V): the IDM-following
command of the inspector's following mode (Alg. 2) and the yield line it stops at. Pure, no
SUMO. (The PID fallback of Alg. 3 and the ``--no-mpc`` target-speed command are in
:mod:`kdqn_sumo.safety.speed_control`, and importable from here.)

:func:`idm_follow_command` runs every ``follow_period`` SUMO steps while the inspector has
switched to IDM following; it predicts with :mod:`kdqn_sumo.safety.prediction` (the inspector's
model) and judges overlaps as the inspector does (:func:`kdqn_sumo.safety.conflicts.classify_pair`).
The inspector builds on this module (:func:`can_stop_at_line`), not the other way round.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.conflicts import STANDING_SPEED as _STANDING
from kdqn_sumo.safety.conflicts import Status, classify_pair
from kdqn_sumo.safety.gaps import critical_headway, gap_check
from kdqn_sumo.safety.prediction import (
    Forecast,
    Paths,
    Scene,
    centre,
    current_lane,
    ego_half,
    evaluate_paths,
    port_geometry,
    predict,
)
from kdqn_sumo.safety.speed_control import PidSpeedController, target_speed_acceleration
from kdqn_sumo.world.geometry import TWO_PI, RoundaboutGeometry, ccw_delta
from kdqn_sumo.world.idm import idm_acceleration
from kdqn_sumo.world.records import Road, VehicleState

_DEFAULT_CFG = InspectorConfig()


# ---------------------------------------------------------------------------------------------
# IDM following (Alg. 2)
# ---------------------------------------------------------------------------------------------


def _follow_profiles(cfg: InspectorConfig) -> list[float]:
    """Constant accelerations [m/s^2] the following mode falls back to, highest first: half
    the IDM's a_max, holding the speed, and braking from gentle to the hardest the ego's
    controller delivers (``ego_brake_max``; the IDM's emergency deceleration if that is lower).
    """
    a_max, b = cfg.idm.a_max, cfg.idm.comfortable_decel
    b_max = min(cfg.idm.emergency_decel, cfg.ego_brake_max)
    cand = {round(x, 6) for x in (0.5 * a_max, 0.0, -1.5, -0.5 * b, -b, -0.5 * (b + b_max))}
    return sorted({a for a in cand if a > -b_max} | {-b_max}, reverse=True)


_REACTION_S = 0.1  # [s] one SUMO step: a new command takes effect at the next one
_STOPPED = 0.05  # [m/s] slower than this the ego counts as standing (at or over its line)

# [rad] how far before its exit's split point an ego on the inner ring lane is "before its exit"
# (a quarter of the ring: the next diverge is the exit's)
_EXIT_LINE_REACH = 0.5 * math.pi


def stop_line_gap(
    ego: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig | None = None
) -> float | None:
    """Distance [m] from the ego's front bumper to its yield line:

    * on an approach, the end of its approach lane (SUMO's stop line, ``port_end_distance``
      from the centre);
    * on the inner ring lane within a quarter of the ring before its exit, the end of that lane
      (where the exit connection leaves it, ``exit_split_deg``, and SUMO's junction begins):
      the exit crosses the outer lane, whose traffic has the right of way (the connection is
      SUMO's minor ``m``), so the ego waits there for a gap as SUMO's HDVs do inside the
      junction.

    Negative (down to ``-stop_line_tolerance``) when the front has crept a little over it.
    ``None`` anywhere else, or farther past the line (committed).
    """
    cfg = cfg or _DEFAULT_CFG
    if ego.road is Road.RING:
        if ego.exit_arm is None or current_lane(ego, geometry) != 1:
            return None
        g = port_geometry(geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg)
        r = geometry.lane_radius(1)
        if cfg.position_reference == "front":
            th = math.atan2(ego.y, ego.x)
        else:  # the front is half a length ahead along the heading
            fx = ego.x + 0.5 * ego.length * math.cos(ego.heading)
            fy = ego.y + 0.5 * ego.length * math.sin(ego.heading)
            th = math.atan2(fy, fx)
        dth = ccw_delta(th, g.split[ego.exit_arm][1])
        if dth > TWO_PI - cfg.stop_line_tolerance / r:
            dth -= TWO_PI  # crept a little over it
        return r * dth if dth <= _EXIT_LINE_REACH else None
    if ego.road is not Road.APPROACH or ego.arm is None:
        return None
    g = port_geometry(geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg)
    ex, ey = g.lane_end[ego.arm][current_lane(ego, geometry)]
    cx, cy = centre(ego, cfg)
    ux, uy = math.cos(ego.heading), math.sin(ego.heading)
    gap = (ex - cx) * ux + (ey - cy) * uy - 0.5 * ego.length
    return gap if gap >= -cfg.stop_line_tolerance else None


def line_stop_acceleration(
    ego: VehicleState,
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    desired_speed: float | None = None,
) -> float | None:
    """IDM's (eq. 26) acceleration [m/s^2] towards the ego's yield line
    (:func:`stop_line_gap`), the line as a standing leader, no harder than the ego's controller
    brakes (``ego_brake_max``); None without a line, past it, or when even that braking,
    applied one SUMO step from now (``_REACTION_S``), cannot stop the ego at the line (too
    late: it has to go on). The IDM's braking towards a standing leader is harsher than a
    constant deceleration; the feasibility is the kinematic one, v^2 <= 2 b (gap - v t_r)."""
    cfg = cfg or _DEFAULT_CFG
    gap = stop_line_gap(ego, geometry, cfg)
    if gap is None:
        return None
    v = max(ego.speed, 0.0)
    b = min(cfg.idm.emergency_decel, cfg.ego_brake_max)
    room = gap - v * _REACTION_S
    if v > _STOPPED and v * v > 2.0 * b * max(room, 0.0):
        return None
    v_des = cfg.follow_desired_speed if desired_speed is None else desired_speed
    v_des = max(min(v_des, geometry.speed_limit), 0.1)
    a_line = idm_acceleration(v, v_des, max(gap + cfg.idm.min_gap, 0.1), 0.0, cfg.idm)
    return max(a_line, -b)


def can_stop_at_line(
    ego: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig | None = None
) -> bool:
    """Whether the ego can still stop at its yield line with the braking its controller
    delivers (:func:`line_stop_acceleration`): the condition under which
    :func:`idm_follow_command` waits there for a gap (and :func:`kdqn_sumo.safety.inspector.inspect`
    yields rather than lower the target speed)."""
    return line_stop_acceleration(ego, geometry, cfg) is not None


def _can_stop_behind(
    scene: Scene,
    i: int,
    j: int,
    nb: VehicleState,
    ego: VehicleState,
    cfg: InspectorConfig,
    ahead: float,
) -> bool:
    """Whether neighbour row ``j``, behind the ego, can stop short of it (by
    ``follower_min_gap``) at the IDM's comfortable deceleration, the ego stopping at its yield
    line ``ahead`` metres on: v^2 / (2 room) <= b."""
    gap0 = float(scene.dist[i, j, 0]) - 0.5 * (ego.length + nb.length)
    room = gap0 + max(ahead, 0.0) - cfg.follower_min_gap
    v = float(scene.v_nb[j, 0])
    return room > 0.0 and v * v <= 2.0 * cfg.idm.comfortable_decel * room


def path_leader(fc: Forecast, row: tuple[float, ...]) -> tuple[VehicleState, float] | None:
    """The nearest neighbour ahead on the ego's path ``row`` (one of ``fc``'s paths: its lane,
    through the entry, round the ring and out to its outlet) and the bumper-to-bumper gap to
    it [m]; None if nobody is. A neighbour is on the path when its centre is within half a lane
    of the path (projected onto a 1 m polyline of it, up to ``d_safe``) and it heads within 60
    deg of the path's direction there."""
    nbs, cfg, ego = fc.nbs, fc.cfg, fc.ego
    if not nbs:
        return None
    s_poly = np.arange(0.0, cfg.d_safe + 1.0, 1.0)[None, :]
    zp, up, _ = evaluate_paths(Paths.of([row]), s_poly)
    zn = np.array([complex(*centre(n, cfg)) for n in nbs])
    dist = np.abs(zn[:, None] - zp)  # (N, M)
    idx = np.argmin(dist, axis=1)
    lat = dist[np.arange(len(nbs)), idx]
    hn = np.exp(1j * np.array([n.heading for n in nbs], dtype=float))
    aligned = (hn * np.conj(up[0, idx])).real > 0.5  # within 60 deg of the path's direction
    on_path = (idx > 0) & (lat < 0.5 * fc.geometry.lane_width) & aligned
    if not on_path.any():
        return None
    j = int(np.flatnonzero(on_path)[np.argmin(s_poly[0, idx[on_path]])])
    leader = nbs[j]
    return leader, float(s_poly[0, idx[j]]) - 0.5 * (ego.length + leader.length)


def idm_follow_command(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    desired_speed: float | None = None,
    forecast: Forecast | None = None,
) -> float:
    """The ego's acceleration [m/s^2] in the inspector's IDM following mode; call every step.

    1. IDM (eq. 26) behind the nearest vehicle ahead on the ego's own path (its lane, through
       the entry, round the ring and out to its outlet); free-road IDM when there is none.
    2. If that command, held over the horizon, overlaps nobody else (with the same prediction
       as :func:`inspect`), it is the answer.
    3. Otherwise, where the ego can still stop at its yield line (:func:`stop_line_gap`: on
       an approach, or on the inner ring lane before its exit): IDM towards that line, so that
       it waits outside the ring (or outside the outer lane) for a gap, as the HDVs' right-of-way
       rules say (Sec. IV-A).
    4. Otherwise the highest of a few slower constant accelerations (down to the hardest braking
       the controller delivers) that overlaps nobody: room for an HDV merging in; when none is
       clear, the one that avoids contact of the bare cars and whose first overlap comes latest
       (e.g. not braking for a vehicle closing from behind). Past the yield line, entering the
       ring or exiting across the outer lane, the fastest that avoids contact: standing there
       blocks the ring.

    Args:
        ego, neighbours, geometry, cfg: as for :func:`inspect`.
        desired_speed: IDM desired speed v_e [m/s]; default ``cfg.follow_desired_speed``.
        forecast: the scene's prediction (:class:`~kdqn_sumo.safety.prediction.Forecast` of
            ``ego`` and ``neighbours``), shared with the inspector at the same instant; made
            here if not given.
    """
    cfg = cfg or _DEFAULT_CFG
    v_des = cfg.follow_desired_speed if desired_speed is None else desired_speed
    v_des = max(min(v_des, geometry.speed_limit), 0.1)
    v = max(ego.speed, 0.0)
    acc = idm_acceleration(v, v_des, None, None, cfg.idm)
    fc = forecast if forecast is not None else Forecast(ego, neighbours, geometry, cfg)
    nbs = fc.nbs
    if not nbs:
        return acc
    row = fc.ego_path(0)  # keeping its lane

    # 1) the leader on the ego's path
    leader_id, acc_leader = None, math.inf
    found = path_leader(fc, row)
    if found is not None:
        leader, gap = found
        leader_id = leader.id
        acc_leader = idm_acceleration(v, v_des, gap, leader.speed, cfg.idm)
    acc = min(acc, acc_leader)

    # 2) is that IDM command itself clear of everybody else over the horizon? (A vehicle that
    #    would end up ahead in the ego's lane but is not on its path yet, e.g. one passing the
    #    entry, counts: IDM from its present distance does not see it crossing.)
    hyps = fc.hyps

    def predicted(profiles: list[float]) -> Scene:
        """The prediction of constant-acceleration profiles (one ego row each)."""
        prof = np.array(profiles, dtype=float)
        targets = np.where(prof > 0.0, v_des, np.where(prof < 0.0, 0.0, v))
        rates = (np.where(prof > 0.0, prof, 1.0), np.where(prof < 0.0, -prof, 1.0))
        return predict(fc, [row] * len(prof), list(targets), ego_half(ego, cfg), rates, core_from=0)

    def judge(
        scene: Scene, i: int, a: float, rank: bool, stop: bool = False
    ) -> tuple[float, bool, tuple]:
        """(acceleration, free, ranking key) of the profile of ego row ``i``. ``stop``: the row
        is a stop in the ego's lane at its yield line, which a vehicle ahead in that lane does
        not hinder, nor one behind that can stop short of it at the IDM's comfortable
        deceleration (:func:`_can_stop_behind`: stopping in one's lane at a yield line is the
        follower's to anticipate, as SUMO's HDVs do). A committed ego is in the junction: the
        HDVs standing there wait for it (SUMO's right of way), so their starting up is not
        predicted."""
        assert scene.core is not None
        first, contact, ahead = math.inf, math.inf, False
        for j in np.flatnonzero(scene.overlap[i].any(axis=1) | scene.tail[i]):
            nb, a_hyp = hyps[int(j)].vehicle, hyps[int(j)].accel
            if nb.id == leader_id and a <= acc + 1e-9:
                continue  # followed by IDM (a faster command closes on it: judged)
            if committed and a_hyp != 0.0 and nb.speed < _STANDING:
                continue
            res = classify_pair(scene, i, int(j), nb, ego, True, cfg)
            if res.status is Status.SAFE:
                continue
            if stop and (
                res.status is Status.LEADER
                or (
                    res.kind == "behind"
                    and _can_stop_behind(scene, i, int(j), nb, ego, cfg, gap_line or 0.0)
                )
            ):
                continue
            first = min(first, float(scene.t[res.first_k]))
            if not rank:
                break
            hit = scene.core[i, int(j)]
            if hit.any():
                t_hit = float(scene.t[np.argmax(hit)])
                if t_hit < contact:
                    contact, ahead = t_hit, res.status is Status.LEADER
        # Ranking when nothing is clear: no contact of the bare cars (or the latest), then
        # the latest overlap of the expanded boundary, then the least braking; the most
        # braking when the first contact is with a vehicle ahead in the ego's lane.
        return (a, first == math.inf, (contact, first, -a if ahead else a))

    gap_line = stop_line_gap(ego, geometry, cfg)
    a_line = line_stop_acceleration(ego, geometry, cfg, desired_speed=v_des)
    # On an approach, waiting at the line needs no other check: only the queue ahead (IDM's
    # leader) is between the ego and its line. On the inner ring lane there is traffic around
    # it, so the wait at its exit line is predicted and judged like every other command.
    wait_unchecked = a_line is not None and ego.road is Road.APPROACH
    a_wait = None if a_line is None else min(a_line, acc)
    # The slower constant accelerations of 3) below (and the wait at the inner lane's exit
    # line), predicted with the IDM command at once (one prediction instead of several; each
    # row's numbers are the same either way).
    lower = [] if wait_unchecked else [a for a in _follow_profiles(cfg) if a < acc - 0.05]
    # Committed: past its yield line or too late to stop there (entering the ring, or leaving
    # the inner lane across the outer one), still crossing into its ring lane (an entry to the
    # inner lane crosses the outer one), or in the exit junction across the outer lane.
    # Braking then only ends with the ego standing in the ring's path: it takes a command that
    # is clear of everybody (faster than the IDM's if need be: slotting in ahead of a
    # follower), else one without contact that does not brake, and brakes only when nothing
    # else avoids contact.
    entering = (
        ego.road is Road.RING
        and ego.ring_lane is not None
        and ego.radius > geometry.lane_radius(ego.ring_lane) + 0.5 * geometry.lane_width
    )
    committed = (
        (ego.road is Road.APPROACH and a_line is None)
        or entering
        or (ego.road is Road.RING and gap_line is not None and a_line is None)
        or (ego.road is Road.OUTLET and ego.radius < geometry.outer_radius + ego.length)
    )
    # (predicted as the constant deceleration that stops it at the line)
    waits = []
    if a_wait is not None and not wait_unchecked and not committed:
        assert gap_line is not None
        waits = [max(-v * v / (2.0 * max(gap_line, 0.05)), -cfg.ego_brake_max)]
    # (a committed ego also tries the faster constant accelerations, up to the IDM's a_max)
    ups = []
    if committed:
        ups = sorted({a for a in (*_follow_profiles(cfg), cfg.idm.a_max) if a > acc + 0.05})
    scene = predicted([acc, *lower, *waits, *ups])
    # Gap acceptance (InspectorConfig.gap_acceptance): short of a line it can stop at, a
    # command that crosses it into a gap a driver rejects is not clear (the wait at the line
    # is not checked: it stops there).
    gaps_apply = cfg.gap_acceptance and a_line is not None and not committed
    t_c = critical_headway(ego, current_lane(ego, geometry), cfg)
    lead = found if ego.road is Road.APPROACH else None

    def gap_ok(a: float) -> bool:
        """Whether constant acceleration ``a`` takes a gap a driver accepts (always, where gap
        acceptance does not apply)."""
        if not gaps_apply:
            return True
        assert gap_line is not None
        return gap_check(
            fc, row, gap_line, (v, a, v_des if a > 0.0 else 0.0), critical_headway=t_c,
            leader=lead,
        ).accepted  # fmt: skip

    first_try = judge(scene, 0, acc, rank=not wait_unchecked)
    if first_try[1] and gap_ok(acc):
        return acc
    if wait_unchecked:
        # Wait at the yield line (behind any queue) for a gap, as the HDVs do (Sec. IV-A).
        return a_wait
    wait_try = judge(scene, len(lower) + 1, a_wait, rank=True, stop=True) if waits else None
    if wait_try is not None and wait_try[1]:
        # Wait at the inner lane's exit line for a gap in the outer lane (SUMO's HDVs wait
        # inside the junction, where the connection yields).
        return a_wait

    # 3) otherwise the highest slower constant acceleration that is clear; if none is, the one
    #    that avoids contact of the bare cars and whose first overlap comes latest (the least
    #    braking among equals).
    tried = [first_try, *(judge(scene, i, a, rank=True) for i, a in enumerate(lower, 1))]
    if wait_try is not None:
        tried.append(wait_try)
    up_from = 1 + len(lower) + len(waits)
    higher = [judge(scene, up_from + i, a, rank=True) for i, a in enumerate(ups)]
    for k, (a, free, _) in enumerate(tried):
        if free and (k == len(lower) + 1 or gap_ok(a)):  # (that row is the wait at the line)
            return a
    if committed:
        # Clear of everybody, faster than the IDM if need be; else without contact, and then
        # holding or gaining speed before braking (a braking ego that cannot stop before the
        # ring ends up standing in it, beyond what the horizon shows); else the latest contact.
        rows = sorted([*tried, *higher], key=lambda r: -r[0])
        for pick in (
            [r for r in rows if r[1]],
            [r for r in rows if r[2][0] == math.inf and r[0] >= 0.0],
            [r for r in rows if r[2][0] == math.inf],
        ):
            if pick:
                return pick[0][0]
        return max(rows, key=lambda r: r[2])[0]
    return max(tried, key=lambda r: r[2])[0]


__all__ = [
    "PidSpeedController",
    "can_stop_at_line",
    "idm_follow_command",
    "line_stop_acceleration",
    "path_leader",
    "stop_line_gap",
    "target_speed_acceleration",
]
