"""The prediction model (paper Sec. IV-C): where the ego and every neighbour will be over the
horizon, vectorised with numpy over vehicles x instants x hypotheses. Pure, no SUMO.

One model, used by the action inspector (Alg. 2, :mod:`kdqn_sumo.safety.inspector`), the
IDM-following command (:mod:`kdqn_sumo.safety.control`) and the min-TTC metric
(:func:`kdqn_sumo.safety.ttc.time_to_collision`).

Every vehicle follows a path of at most four pieces (:func:`path_of`), a straight approach to its
merge point, an arc of the ring (the radius easing from its current one to its lane's: lane
changes, entries), a straight exit connection and the outlet lane (in the exit junction, an arc
as two chords). Within 10 m of travel these paths stay within 0.6 m of SUMO's lane shapes on
the exit lanes, and within 2.5 m on the entry lanes (``tests/test_junction_paths.py``).
Neighbours keep their speed; those accelerating or braking are also predicted with that
acceleration, slow ones on the ring also speeding up as IDM would (Sec. IV-A)
(:func:`hypotheses`). The ego's speed moves towards a
candidate's target speed with bounded acceleration (:func:`speed_profile`). Vehicles are oriented
rectangles; :func:`overlaps` is a separating-axis test of the ego's (expanded) rectangle against
the neighbours' at every sampled instant. :func:`predict` puts these together for a set of ego
candidates against every neighbour hypothesis (a :class:`Scene`).

The parameters are the inspector's (:class:`kdqn_sumo.safety.config.InspectorConfig`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from kdqn_sumo.safety.leaders import behind_leaders, can_bind, leaders
from kdqn_sumo.safety.planner import ring_lane_of
from kdqn_sumo.world.geometry import TWO_PI, RoundaboutGeometry
from kdqn_sumo.world.idm import idm_acceleration
from kdqn_sumo.world.records import Road, VehicleState

if TYPE_CHECKING:
    from kdqn_sumo.safety.config import InspectorConfig


def current_lane(ego: VehicleState, geometry: RoundaboutGeometry) -> int:
    """Lane index of a vehicle: the ring lane on the ring (0 outer), the lane index on an arm."""
    if ego.road is Road.RING:
        return ring_lane_of(ego, geometry)
    return ego.lane_index


NO_LANE = -1  # lane code of junction pieces: never "the same lane" as anything


def _code_ring(lane: int) -> int:
    return 100 + lane


def _code_approach(arm: int, lane: int) -> int:
    return 200 + 10 * arm + lane


def _code_outlet(arm: int | None, lane: int) -> int:
    return NO_LANE if arm is None else 300 + 10 * arm + lane


def port_lane_offset(geometry: RoundaboutGeometry, lane_index: int) -> float:
    """Lateral offset [m] of an arm lane's centre line from the arm's axis, as in the generated
    network (:meth:`RoundaboutGeometry.arm_lane_offset`: lane 1 next to the splitter island,
    lane 0 outside it)."""
    return geometry.arm_lane_offset(lane_index)


_PATH_FIELDS = (
    "ax", "ay", "aux", "auy", "aL", "a_code",
    "th0", "r0", "r1", "s_tr", "b_lt", "bL", "b_code",
    "cx", "cy", "cux", "cuy", "cL",
    "dx", "dy", "dux", "duy", "d_code",
)  # fmt: skip
# A: straight (x, y, unit direction, length, lane code). B: ring arc from polar (th0, r0), the
# radius easing to r1 over the first s_tr metres (b_lt of them along the ring), length bL. C:
# straight exit connection. D: the outlet lane, straight and unbounded.


def _transition(r0: float, r1: float, length: float) -> tuple[float, float]:
    """(path length, length along the ring) [m] of a radius change r0 -> r1 over ``length``
    metres of path (at least the radial distance)."""
    dr = abs(r1 - r0)
    s_tr = max(length, dr + 0.5)
    return s_tr, math.sqrt(s_tr * s_tr - dr * dr)


def _ring_arc_end(r0: float, r1: float, s_tr: float, lt: float, dtheta: float) -> float:
    """Arc length [m] along a ring piece at which its polar angle has advanced by ``dtheta``.

    Inverse of the angle law of :func:`evaluate_paths`: over the transition (fraction f of s_tr) the
    angle is lt f / (r0 + (r1 - r0) f / 2); after it, it grows by 1 / r1 per metre.
    """
    th_tr = lt / (0.5 * (r0 + r1))
    if dtheta <= th_tr:
        return s_tr * dtheta * r0 / (lt - 0.5 * dtheta * (r1 - r0))
    return s_tr + (dtheta - th_tr) * r1


@dataclass(frozen=True, slots=True)
class _Geo:
    """Per-geometry constants of the ports used by :func:`path_of` (computed once)."""

    radius: tuple[float, float]  # [m] by ring lane
    lane_end: tuple[tuple[tuple[float, float], tuple[float, float]], ...]  # [m] by arm, lane
    entry: tuple[tuple[tuple[float, float, float, float], ...], ...]  # th0, r0, s_tr, lt
    split: tuple[tuple[float, float], ...]  # [rad] by arm, lane: where exits leave the ring
    outlet_start: tuple[tuple[tuple[float, float], tuple[float, float]], ...]  # [m]
    axis: tuple[tuple[float, float], ...]  # unit vector of each arm's axis, outwards


@functools.lru_cache(maxsize=16)
def port_geometry(
    geometry: RoundaboutGeometry,
    port_end: float,
    entry_join_deg: tuple[float, float],
    exit_split_deg: tuple[float, float],
) -> _Geo:
    arms = range(geometry.n_arms)
    axis = tuple((math.cos(geometry.arm_angle(a)), math.sin(geometry.arm_angle(a))) for a in arms)
    radius = (geometry.lane_radius(0), geometry.lane_radius(1))

    def port_point(arm: int, lane: int, side: float) -> tuple[float, float]:
        ux, uy = axis[arm]
        off = side * port_lane_offset(geometry, lane)  # side +1: counter-clockwise (entrance)
        return (port_end * ux - off * uy, port_end * uy + off * ux)

    def entry(arm: int, lane: int) -> tuple[float, float, float, float]:
        x, y = port_point(arm, lane, 1.0)
        th0, r0 = math.atan2(y, x), math.hypot(x, y)
        join = geometry.arm_angle(arm) + math.radians(entry_join_deg[lane])
        lt = ((join - th0) % TWO_PI) * 0.5 * (r0 + radius[lane])
        s_tr = math.hypot(lt, r0 - radius[lane])
        return (th0, r0, s_tr, lt)

    return _Geo(
        radius=radius,
        lane_end=tuple((port_point(a, 0, 1.0), port_point(a, 1, 1.0)) for a in arms),
        entry=tuple((entry(a, 0), entry(a, 1)) for a in arms),
        split=tuple(
            tuple(geometry.arm_angle(a) - math.radians(exit_split_deg[ln]) for ln in (0, 1))
            for a in arms
        ),
        outlet_start=tuple((port_point(a, 0, -1.0), port_point(a, 1, -1.0)) for a in arms),
        axis=axis,
    )


_ZEROS_CD = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, float(NO_LANE))


def centre(v: VehicleState, cfg: InspectorConfig) -> tuple[float, float]:
    """Centre of a vehicle's rectangle [m] (its (x, y) may be the front bumper's middle)."""
    if cfg.position_reference == "front":
        h = 0.5 * v.length
        return (v.x - h * math.cos(v.heading), v.y - h * math.sin(v.heading))
    return (v.x, v.y)


def path_of(
    v: VehicleState,
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig,
    *,
    lane_shift: int = 0,
    exit_arm: int | None = None,
    ports: _Geo | None = None,
) -> tuple[float, ...]:
    """The path parameters of a vehicle's centre (see ``_PATH_FIELDS``), with an optional lane
    change (SUMO's are instantaneous: the path jumps sideways to the other lane).

    * approach: straight to the end of its lane, then the entry connection into the ring lane of
      the same index (the radius easing onto it, joining at ``entry_join_deg``);
    * ring (the entry and through junction lanes included): from where it is, easing onto its
      lane's radius; with a known exit, until ``exit_split_deg`` before the exit's axis, then a
      straight connection to the start of the outlet lane of the same index, then that lane;
    * outlet: in the exit junction, the circular arc that leaves along its heading and meets
      the start of its outlet lane (as two chords: SUMO's exit lanes curve), then that lane;
      on the outlet lane, straight along its heading.
    """
    g = ports or port_geometry(
        geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg
    )
    inf = math.inf
    ch, sh = math.cos(v.heading), math.sin(v.heading)
    lane0 = current_lane(v, geometry)
    lane = min(max(lane0 + lane_shift, 0), 1)
    side = geometry.lane_width * (lane - lane0)
    x, y = centre(v, cfg)
    if v.road is Road.OUTLET and v.arm is not None:
        # In the exit junction (short of its outlet lane's start): an arc to that start, then
        # the outlet lane. SUMO's exit lanes curve from the ring's tangent to the arm's
        # axis; straight along the heading strays up to 5.5 m from them within 10 m.
        px, py = x - sh * side, y + ch * side
        tx, ty = g.outlet_start[v.arm][lane]
        ux, uy = g.axis[v.arm]
        dx, dy = tx - px, ty - py
        dist = math.hypot(dx, dy)
        if dist > 0.5 and dx * ux + dy * uy > 0.0:
            # The circular arc leaving along the heading through that start, as two chords
            # (from the arc's middle the second): the tangent-chord angle phi splits in halves.
            phi = math.atan2(ch * dy - sh * dx, ch * dx + sh * dy)
            if abs(phi) > 0.5 * math.pi:
                phi = 0.0  # (heading away from it: the one chord)
            c1 = 0.5 * dist / math.cos(0.5 * phi)
            h1 = v.heading + 0.5 * phi
            mx, my = px + c1 * math.cos(h1), py + c1 * math.sin(h1)
            c2 = math.hypot(tx - mx, ty - my)
            code = _code_outlet(v.arm, lane)
            return (
                px, py, math.cos(h1), math.sin(h1), c1, NO_LANE,
                *(0.0, 1.0, 1.0, 1.0, 1.0, 0.0, NO_LANE),
                *(mx, my, (tx - mx) / c2, (ty - my) / c2, c2),
                *(tx, ty, ux, uy, code),
            )  # fmt: skip
    if v.road is Road.OUTLET or (v.road is Road.APPROACH and v.arm is None):
        code = _code_outlet(v.arm, lane) if v.road is Road.OUTLET else NO_LANE
        px, py = x - sh * side, y + ch * side
        return (px, py, ch, sh, inf, code, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, NO_LANE, *_ZEROS_CD)

    r1 = g.radius[lane]
    if v.road is Road.APPROACH:
        assert v.arm is not None
        px, py = x - sh * side, y + ch * side
        ex, ey = g.lane_end[v.arm][lane]
        dx, dy = ex - px, ey - py
        dist = math.hypot(dx, dy)
        if dist > 0.5 and dx * ch + dy * sh > 0.0:
            a_piece = (px, py, dx / dist, dy / dist, dist, _code_approach(v.arm, lane))
            th0, r0, s_tr, lt = g.entry[v.arm][lane]
        else:  # at or past the end of its lane: continue as on the entry connection
            a_piece = (px, py, ch, sh, 0.0, NO_LANE)
            th0, r0 = math.atan2(py, px), math.hypot(px, py)
            s_tr, lt = _transition(r0, r1, v.speed * cfg.lane_convergence_time)
    else:  # ring
        a_piece = (x, y, ch, sh, 0.0, NO_LANE)
        th0, r0 = math.atan2(y, x), math.hypot(x, y)
        t_tr = cfg.lane_change_duration if lane != lane0 else cfg.lane_convergence_time
        s_tr, lt = _transition(r0, r1, max(v.speed * t_tr, 1.0))

    if exit_arm is None:
        return (*a_piece, th0, r0, r1, s_tr, lt, inf, _code_ring(lane), *_ZEROS_CD)

    dtheta = (g.split[exit_arm][lane] - th0) % TWO_PI
    if dtheta > TWO_PI - 0.35:
        dtheta = 0.0  # (20 deg) just past the point where its exit leaves the ring: exiting now
    b_len = _ring_arc_end(r0, r1, s_tr, lt, dtheta)
    f = min(b_len / s_tr, 1.0)
    r_end = r0 + (r1 - r0) * f
    th_end = th0 + dtheta
    cx, cy = r_end * math.cos(th_end), r_end * math.sin(th_end)
    tx, ty = g.outlet_start[exit_arm][lane]
    ux, uy = g.axis[exit_arm]
    c_len = max(math.hypot(tx - cx, ty - cy), 1e-6)
    return (
        *a_piece,
        *(th0, r0, r1, s_tr, lt, b_len, _code_ring(lane)),
        *(cx, cy, (tx - cx) / c_len, (ty - cy) / c_len, c_len),
        *(tx, ty, ux, uy, _code_outlet(exit_arm, lane)),
    )


_COL = {name: i for i, name in enumerate(_PATH_FIELDS)}
_CPLX_X = [_COL[n] for n in ("ax", "aux", "cx", "cux", "dx", "dux")]
_CPLX_Y = [_COL[n] for n in ("ay", "auy", "cy", "cuy", "dy", "duy")]


@dataclass(frozen=True, slots=True)
class Paths:
    """Path parameters of R vehicles: ``p[r, _COL[name]]`` for each field of ``_PATH_FIELDS``."""

    p: np.ndarray  # (R, len(_PATH_FIELDS))

    @classmethod
    def of(cls, rows: Sequence[tuple[float, ...]]) -> Paths:
        return cls(np.array(rows, dtype=float).reshape(len(rows), len(_PATH_FIELDS)))


def evaluate_paths(paths: Paths, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose on each path at arc lengths ``s`` (R, K).

    Returns:
        position ``x + i y`` [m] (complex), heading as a unit complex number, lane code; each
        (R, K). Pieces are taken in order A (straight), B (ring arc), C (straight), D (straight,
        unbounded).
    """
    p = paths.p

    def col(name: str) -> np.ndarray:
        return p[:, _COL[name], None]  # (R, 1)

    # The six complex columns (A, C, D start points and directions) in two numpy calls.
    xy = p[:, _CPLX_X] + 1j * p[:, _CPLX_Y]  # (R, 6)
    za, ua, zc, uc, zd, ud = (xy[:, i, None] for i in range(6))
    a_len, b_len, c_len = col("aL"), col("bL"), col("cL")
    r0, r1, s_tr, lt = col("r0"), col("r1"), col("s_tr"), col("b_lt")
    in_a = s < a_len
    rem = s - a_len  # -inf where A is unbounded
    in_b = (rem < b_len) & ~in_a
    sb = np.minimum(np.maximum(rem, 0.0), b_len)  # np.clip, without its Python wrapper
    in_tr = sb < s_tr
    frac = np.minimum(sb / s_tr, 1.0)
    dr = r1 - r0
    th = col("th0") + np.where(
        in_tr, lt * frac / (r0 + 0.5 * dr * frac), lt / (0.5 * (r0 + r1)) + (sb - s_tr) / r1
    )
    e = np.exp(1j * th)
    k = dr / lt  # radial over tangential progress in the transition: heading turned by -atan(k)
    tilt = (1.0 - 1j * k) / np.sqrt(1.0 + k * k)
    z_b = (r0 + dr * frac) * e
    u_b = 1j * e * np.where(in_tr, tilt, 1.0)
    rem2 = rem - b_len
    in_c = (rem2 < c_len) & ~in_a & ~in_b
    z = np.where(
        in_a,
        za + ua * np.minimum(s, a_len),
        np.where(
            in_b,
            z_b,
            np.where(
                in_c,
                zc + uc * np.minimum(np.maximum(rem2, 0.0), c_len),
                zd + ud * np.maximum(rem2 - c_len, 0.0),
            ),
        ),
    )
    u = np.where(in_a, ua, np.where(in_b, u_b, np.where(in_c, uc, ud)))
    code = np.where(
        in_a, col("a_code"), np.where(in_b, col("b_code"), np.where(in_c, -1.0, col("d_code")))
    )
    return z, u, code


def speed_profile(
    v0: float | np.ndarray,
    v_target: np.ndarray,
    accel: np.ndarray,
    decel: np.ndarray,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] and speed [m/s] at times ``t`` (K,) of R profiles that start at ``v0``
    (scalar or (R,)) and move towards ``v_target`` (R,) with acceleration ``accel`` or braking
    ``decel`` (R,), > 0, then hold it. Shapes (R, K)."""
    vt = v_target[:, None]
    v0 = (
        np.asarray(v0, dtype=float)
        if isinstance(v0, np.ndarray)
        else np.full(v_target.shape, v0, dtype=float)  # (np.broadcast_to costs 5-10x more)
    )[:, None]
    up = vt >= v0
    rate = np.where(up, accel[:, None], decel[:, None])
    a = np.where(up, rate, -rate)
    t_reach = np.abs(vt - v0) / rate
    tt = np.minimum(t[None, :], t_reach)
    s = v0 * tt + 0.5 * a * tt * tt + vt * (t[None, :] - tt)
    return s, v0 + a * tt


def overlaps(
    ze: np.ndarray, ue: np.ndarray, e_half: tuple[float, float],
    zn: np.ndarray, un: np.ndarray, n_half: tuple[np.ndarray, np.ndarray],
    e_core: tuple[float, float] | None = None,
    core_from: int = 0,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Separating-axis test of ego rectangles (A, K) against neighbour rectangles (N, K).

    Args:
        ze, ue: ego centres (complex, [m]) and unit headings, (A, K).
        e_half: the ego's (half length, half width) [m], margins included.
        zn, un: the neighbours', (N, K).
        n_half: the neighbours' (half length, half width) [m], arrays of shape (N, 1).
        e_core: a second, smaller ego rectangle (the bare car) to test as well, or ``None``.
        core_from: test ``e_core`` only for the ego rows from this one on.

    Returns:
        overlap (A, N, K) bool, the same for ``e_core`` (rows ``core_from:``, or ``None``),
        and the neighbour's
        position in the ego's frame: longitudinal, lateral [m] and the centre distance [m].
    """
    d = zn[None] - ze[:, None]  # (A, N, K)
    ce = np.conj(ue)[:, None]
    rel = d * ce  # in the ego's frame
    lon, lat = rel.real, rel.imag
    rot = un[None] * ce  # relative heading
    cr, sr = np.abs(rot.real), np.abs(rot.imag)
    reln = d * np.conj(un)[None]  # in the neighbour's frame
    p_fe, p_ne = np.abs(lon), np.abs(lat)
    p_fn, p_nn = np.abs(reln.real), np.abs(reln.imag)
    hl_n, hw_n = n_half[0][None], n_half[1][None]
    r_fe, r_ne = hl_n * cr + hw_n * sr, hl_n * sr + hw_n * cr

    def overlap(half: tuple[float, float], r: slice) -> np.ndarray:
        hl_e, hw_e = half
        sep = p_fe[r] > hl_e + r_fe[r]
        sep |= p_ne[r] > hw_e + r_ne[r]
        sep |= p_fn[r] > hl_n + hl_e * cr[r] + hw_e * sr[r]
        sep |= p_nn[r] > hw_n + hl_e * sr[r] + hw_e * cr[r]
        return ~sep

    core = overlap(e_core, slice(core_from, None)) if e_core is not None else None
    return overlap(e_half, slice(None)), core, lon, lat, np.abs(d)


@dataclass(frozen=True, slots=True)
class Scene:
    """Predicted ego candidates (A rows) against neighbours (N rows) at K instants."""

    t: np.ndarray  # (K,) [s]
    s_ego: np.ndarray  # (A, K) [m] arc length along each ego path
    v_ego: np.ndarray  # (A, K) [m/s]
    v_nb: np.ndarray  # (N, K) [m/s]
    ego_code: np.ndarray  # (A, K)
    nb_code: np.ndarray  # (N, K)
    overlap: np.ndarray  # (A, N, K), the ego's expanded boundary
    core: np.ndarray | None  # (A - core_from, N, K), the bare cars (when asked for)
    core_from: int  # first ego row of ``core``
    lon: np.ndarray  # (A, N, K)
    lat: np.ndarray  # (A, N, K)
    dist: np.ndarray  # (A, N, K)
    tail: np.ndarray  # (A, N) an HDV still closing on the ego from behind at the horizon's end
    #                   would have to brake harder than follower_max_decel (see tail_risk)


def tail_risk(
    ego_code: np.ndarray, nb_code: np.ndarray, v_ego: np.ndarray, v_nb: np.ndarray,
    lon: np.ndarray, dist: np.ndarray, half_len: np.ndarray, cfg: InspectorConfig,
) -> np.ndarray:  # fmt: skip
    """(A, N) bool: at the last instant the neighbour is behind the ego in its lane, faster,
    and would need more than ``follower_max_decel`` to match the ego's speed before the gap
    shrinks below ``follower_min_gap`` (dv^2 / 2 gap). This carries the check of a merge in
    front of a faster HDV past the end of a short horizon. Nothing with T_n = 0."""
    if lon.shape[-1] < 2:
        return np.zeros(lon.shape[:2], dtype=bool)
    same = (ego_code[:, None, -1] == nb_code[None, :, -1]) & (ego_code[:, None, -1] >= 0)
    dv = v_nb[None, :, -1] - v_ego[:, None, -1]
    gap = dist[:, :, -1] - half_len[None, :] - cfg.follower_min_gap
    need = dv * dv / (2.0 * np.maximum(gap, 0.1))
    return same & (lon[:, :, -1] < 0.0) & (dv > 0.0) & (need > cfg.follower_max_decel)


def sample_times(cfg: InspectorConfig) -> np.ndarray:
    """Prediction instants [s]: every prediction_dt / substeps over T_n steps."""
    step = cfg.prediction_dt / cfg.substeps
    return np.arange(cfg.horizon_steps * cfg.substeps + 1, dtype=float) * step


class Hypothesis(NamedTuple):
    """One predicted future of a neighbour (:func:`hypotheses`)."""

    vehicle: VehicleState
    accel: float  # [m/s^2] held until ``v_end``
    v_end: float  # [m/s]
    lane_shift: int = 0  # ring lanes it changes by at once (-1: inner to outer)
    # behind its leader: (s [m], v [m/s]) at the instants of sample_times, IDM's interaction
    # with the leader capping (accel, v_end) (leaders.behind_leaders); None: (accel, v_end)
    profile: tuple[tuple[float, ...], tuple[float, ...]] | None = None


def hypotheses(
    nbs: Sequence[VehicleState], geometry: RoundaboutGeometry, cfg: InspectorConfig
) -> list[Hypothesis]:
    """Predicted futures of the neighbours, each along its path to its outlet (``exit_arm``,
    when known; round the ring otherwise).

    Every neighbour at constant speed in its lane. One that accelerates or brakes noticeably
    also with its current acceleration, held for ``accel_hold_time``. One on the ring slower
    than ``hdv_desired_speed`` also speeding up to it as IDM would on a free road (Sec. IV-A): a
    queue dissolving, an HDV accelerating out of an entry; one faster than it also slowing down
    to it as IDM would (an HDV ahead of a merging ego closes the gap). One on the inner ring
    lane whose outlet is within ``exit_change_reach_deg`` also changing to the outer lane now,
    at constant speed (SUMO's HDVs leave from the outer lane). All of them must be clear.
    """
    cap = geometry.speed_limit
    out = [Hypothesis(n, 0.0, max(n.speed, 0.0)) for n in nbs]
    reach = math.radians(cfg.exit_change_reach_deg)
    split = port_geometry(
        geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg
    ).split  # [rad] where each exit leaves each ring lane
    for n in nbs:
        v = max(n.speed, 0.0)
        if abs(n.accel) >= cfg.accel_hypothesis_min:
            out.append(
                Hypothesis(
                    n, n.accel, min(max(v + n.accel * cfg.accel_hold_time, 0.0), max(cap, v))
                )
            )
        v_d = min(cfg.hdv_desired_speed, cap)
        if n.road is Road.RING and v < v_d - 1.0:
            a_up = idm_acceleration(v, v_d, None, None, cfg.idm)
            if a_up >= cfg.accel_hypothesis_min and n.accel < a_up - cfg.accel_hypothesis_min:
                out.append(Hypothesis(n, a_up, v_d))
        elif n.road is Road.RING and v > v_d + 1.0:
            a_dn = idm_acceleration(v, v_d, None, None, cfg.idm)
            if a_dn <= -cfg.accel_hypothesis_min and n.accel > a_dn + cfg.accel_hypothesis_min:
                out.append(Hypothesis(n, a_dn, v_d))
        if (
            reach > 0.0
            and n.road is Road.RING
            and n.exit_arm is not None
            and current_lane(n, geometry) == 1
            and (split[n.exit_arm][0] - math.atan2(n.y, n.x)) % TWO_PI <= reach
        ):
            out.append(Hypothesis(n, 0.0, v, -1))  # to the outer lane, then out
    return out + behind_their_leaders(out, nbs, geometry, cfg)


def behind_their_leaders(
    hyps: Sequence[Hypothesis],
    nbs: Sequence[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig,
) -> list[Hypothesis]:
    """One more hypothesis for each of ``hyps`` that keeps its lane and does not speed up (the
    constant speed, a braking held) whose vehicle has a leader within ``leader_reach``
    (:func:`~kdqn_sumo.safety.leaders.leaders`) and would close on it inside IDM's desired gap:
    the same, capped by IDM behind that leader (its leader at constant speed), so that a queue
    ahead is foreseen. The hypothesis it caps stays: both must be clear (the leader may yet
    move on, the follower may yet brake)."""
    found = leaders(nbs, geometry, cfg.leader_reach)
    if not found:
        return []
    index = {n.id: i for i, n in enumerate(nbs)}
    t = sample_times(cfg)
    rows = []
    for h in hyps:  # keeping its lane, not speeding up (a queue ahead means braking)
        i = index.get(h.vehicle.id)
        if h.lane_shift != 0 or h.accel > 0.0 or i not in found:
            continue
        j, gap = found[i]
        v0 = max(h.vehicle.speed, 0.0)
        if can_bind(v0, h.accel, h.v_end, gap, max(nbs[j].speed, 0.0), float(t[-1]), cfg.idm):
            rows.append(h)
    if not rows:
        return []
    v0 = np.array([max(h.vehicle.speed, 0.0) for h in rows], dtype=float)
    acc = np.array([h.accel for h in rows], dtype=float)
    v_end = np.array([h.v_end for h in rows], dtype=float)
    rate = np.maximum(np.abs(acc), 1e-6)
    s, v = speed_profile(v0, v_end, rate, rate, t)
    lead = [found[index[h.vehicle.id]] for h in rows]
    gap0 = np.array([g for _, g in lead], dtype=float)
    v_lead = np.array([max(nbs[j].speed, 0.0) for j, _ in lead], dtype=float)
    s, v, bound = behind_leaders(s, v, acc, v_end, gap0, v_lead, t, cfg.idm)
    return [
        h._replace(profile=(tuple(s[r].tolist()), tuple(v[r].tolist())))
        for r, h in enumerate(rows)
        if bound[r]
    ]


class NeighbourSamples(NamedTuple):
    """Every neighbour hypothesis of a :class:`Forecast` sampled at its instants: N rows, K
    columns."""

    s: np.ndarray  # (N, K) [m] arc length along its path
    v: np.ndarray  # (N, K) [m/s]
    z: np.ndarray  # (N, K) centre, x + i y [m]
    u: np.ndarray  # (N, K) heading, a unit complex number
    code: np.ndarray  # (N, K) lane code
    half: tuple[np.ndarray, np.ndarray]  # (half length, half width) [m], each (N, 1)


_OWN = object()  # Forecast.path's default: the vehicle's own exit


class Forecast:
    """The prediction of one scene at one instant, made once and read by every part of the
    safety layer that looks ahead from it: the action inspector (:func:`inspect`), the min-TTC
    metric, the IDM-following command and the MPC's neighbour prediction.

    From a snapshot (the ego and its neighbours, as read from SUMO at one step) it holds the
    neighbours within ``d_safe``, their hypotheses (:func:`hypotheses`), every path it was asked
    for (:func:`path_of`, by vehicle id, lane shift and exit: the ego's by action, the
    neighbours' by hypothesis, the MPC's with its own exit rule) and the hypotheses sampled at
    the inspector's instants (:func:`sample_times`, (N, K) arrays). Each is computed once, when
    first read. A forecast belongs to one snapshot: build a new one after a SUMO step.
    """

    __slots__ = (
        "ego", "geometry", "cfg", "ports", "t", "_neighbours", "_nbs", "_hyps", "_paths",
        "_samples",
    )  # fmt: skip

    def __init__(
        self,
        ego: VehicleState,
        neighbours: Iterable[VehicleState],
        geometry: RoundaboutGeometry,
        cfg: InspectorConfig,
    ) -> None:
        self.ego, self.geometry, self.cfg = ego, geometry, cfg
        self.ports = port_geometry(
            geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg
        )
        self.t = sample_times(cfg)  # (K,) [s]
        self._neighbours = neighbours
        self._nbs: list[VehicleState] | None = None
        self._hyps: list[Hypothesis] | None = None
        self._paths: dict[tuple[str, int, int | None], tuple[float, ...]] = {}
        self._samples: NeighbourSamples | None = None

    @property
    def nbs(self) -> list[VehicleState]:
        """The neighbours within ``d_safe`` of the ego (those the inspector predicts)."""
        if self._nbs is None:
            self._nbs = near(self.ego, self._neighbours, self.cfg.d_safe)
        return self._nbs

    @property
    def hyps(self) -> list[Hypothesis]:
        """The neighbours' hypotheses (:func:`hypotheses`), N rows."""
        if self._hyps is None:
            self._hyps = hypotheses(self.nbs, self.geometry, self.cfg)
        return self._hyps

    def path(self, v: VehicleState, lane_shift: int = 0, exit_arm: Any = _OWN) -> tuple[float, ...]:
        """:func:`path_of` ``v`` with ``lane_shift`` towards ``exit_arm`` (default its own
        ``exit_arm``; ``None``: round the ring), computed once."""
        arm = v.exit_arm if exit_arm is _OWN else exit_arm
        key = (v.id, lane_shift, arm)
        row = self._paths.get(key)
        if row is None:
            row = path_of(
                v, self.geometry, self.cfg, lane_shift=lane_shift, exit_arm=arm, ports=self.ports
            )
            self._paths[key] = row
        return row

    def ego_path(self, lane_shift: int = 0) -> tuple[float, ...]:
        """The ego's path towards its outlet, ``lane_shift`` lanes over (an action's lane)."""
        return self.path(self.ego, lane_shift)

    def samples(self) -> NeighbourSamples:
        """Every hypothesis along its path at the instants ``t``: from its speed, with its
        acceleration held until its end speed (:func:`speed_profile`)."""
        if self._samples is None:
            self._sample()
        assert self._samples is not None
        return self._samples

    def _sample(
        self, ego_rows: Sequence[tuple[float, ...]] = (), s_ego: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Sample the hypotheses (once) and the ego rows ``ego_rows`` at arc lengths ``s_ego``
        (A, K) in one evaluation of the paths; the ego rows' (z, u, code), if any."""
        hyps = self.hyps
        nbs = [h.vehicle for h in hyps]
        v0 = np.array([max(n.speed, 0.0) for n in nbs], dtype=float)
        acc = np.array([h.accel for h in hyps], dtype=float)
        v_end = np.array([h.v_end for h in hyps], dtype=float)
        rate = np.maximum(np.abs(acc), 1e-6)
        s_n, v_n = speed_profile(v0, v_end, rate, rate, self.t)
        for r, h in enumerate(hyps):  # behind a leader: the profile hypotheses() made
            if h.profile is not None:
                s_n[r], v_n[r] = h.profile
        rows = [*ego_rows, *(self.path(h.vehicle, h.lane_shift) for h in hyps)]
        n_a = len(ego_rows)
        z, u, code = evaluate_paths(
            Paths.of(rows), s_n if s_ego is None else np.concatenate([s_ego, s_n], axis=0)
        )
        half = (
            np.array([0.5 * n.length for n in nbs], dtype=float).reshape(-1, 1),
            np.array([0.5 * n.width for n in nbs], dtype=float).reshape(-1, 1),
        )
        self._samples = NeighbourSamples(s_n, v_n, z[n_a:], u[n_a:], code[n_a:], half)
        return (z[:n_a], u[:n_a], code[:n_a]) if n_a else None


def predict(
    forecast: Forecast,
    ego_rows: Sequence[tuple[float, ...]],
    ego_targets: Sequence[float],
    e_half: tuple[float, float],
    ego_rates: tuple[np.ndarray, np.ndarray] | None = None,
    core_from: int | None = None,
    ego_profiles: tuple[np.ndarray, np.ndarray] | None = None,
) -> Scene:
    """Sample every ego candidate (A rows: its paths ``ego_rows`` and target speeds) at the
    forecast's instants and test them for overlaps with every neighbour hypothesis (N rows, see
    :func:`hypotheses`, sampled once by :meth:`Forecast.samples`).

    ``ego_rates`` are the (acceleration, braking) [m/s^2] of each ego row, > 0; default the
    config's ``ego_accel`` / ``ego_decel``. ``core_from`` also tests the bare ego rectangle, for
    the ego rows from that one on. ``ego_profiles``: the rows' (s [m], v [m/s]) at the
    forecast's instants, each (A, K), instead of those of the targets and rates (e.g. an ego
    held behind its leader).
    """
    ego, cfg, t = forecast.ego, forecast.cfg, forecast.t
    n_a = len(ego_rows)
    if ego_rates is None:
        ego_rates = (np.full(n_a, cfg.ego_accel), np.full(n_a, cfg.ego_decel))
    if ego_profiles is not None:
        s_e, v_e = ego_profiles
    else:
        s_e, v_e = speed_profile(
            max(ego.speed, 0.0), np.asarray(ego_targets, dtype=float), *ego_rates, t
        )
    if forecast._samples is None:  # the neighbours' and the ego's in one evaluation
        ego_part = forecast._sample(ego_rows, s_e)
        assert ego_part is not None
        z, u, code = ego_part
    else:
        z, u, code = evaluate_paths(Paths.of(ego_rows), s_e)
    nb = forecast.samples()
    e_core = None if core_from is None else (0.5 * ego.length, 0.5 * ego.width)
    overlap, core_ov, lon, lat, dist = overlaps(
        z, u, e_half, nb.z, nb.u, nb.half, e_core, core_from or 0
    )
    half_len = 0.5 * (ego.length + nb.half[0][:, 0] * 2.0)
    tail = tail_risk(code, nb.code, v_e, nb.v, lon, dist, half_len, cfg)
    return Scene(
        t, s_e, v_e, nb.v, code, nb.code, overlap, core_ov, core_from or 0, lon, lat, dist, tail,
    )  # fmt: skip


def positions(
    vehicles: Sequence[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig,
    t: np.ndarray,
    v0: np.ndarray,
    accel: np.ndarray,
    v_end: np.ndarray,
) -> np.ndarray:
    """Where each vehicle's reference point (its ``x, y``: the front bumper's middle with
    ``position_reference="front"``, half a length ahead of the centre on the centre's path) is
    at times ``t`` (K,), as ``x + i y`` [m], shape (N, K): along its path (:func:`path_of`: its lane, and out at its outlet when ``exit_arm`` is
    known), from speed ``v0`` (N,) with acceleration ``accel`` (N,) until ``v_end`` (N,), then
    holding it. The MPC's neighbour prediction (:mod:`kdqn_sumo.safety.mpc`)."""
    ports = port_geometry(geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg)
    rows = [path_of(v, geometry, cfg, exit_arm=v.exit_arm, ports=ports) for v in vehicles]
    rate = np.maximum(np.abs(accel), 1e-6)
    s, _ = speed_profile(v0, v_end, rate, rate, t)
    if cfg.position_reference == "front":  # half a length further along the centre's path
        s = s + 0.5 * np.array([v.length for v in vehicles], dtype=float)[:, None]
    return evaluate_paths(Paths.of(rows), s)[0]


def ego_half(ego: VehicleState, cfg: InspectorConfig) -> tuple[float, float]:
    return (0.5 * ego.length + cfg.margin_longitudinal, 0.5 * ego.width + cfg.margin_lateral)


def near(
    ego: VehicleState, neighbours: Iterable[VehicleState], radius: float
) -> list[VehicleState]:
    return [n for n in neighbours if n.id != ego.id and ego.distance_to(n) <= radius]
