"""The MPC's neighbour prediction and selection written plainly in numpy: the reference that
``kdqn_sumo.safety.mpc._select_fast`` (the one selector the controller uses, in plain floats) must
match bit for bit (test_mpc.py::test_fast_selection_matches_the_full_one), and what the
prediction tests read.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kdqn_sumo.safety.mpc import MpcConfig, PathKind, PathSpec, _times
from kdqn_sumo.world.records import Road, VehicleState


def _travel(v0: np.ndarray, a: np.ndarray, t: np.ndarray, v_cap: float) -> np.ndarray:
    """Distance [m] covered at times ``t`` (T,) from speeds ``v0`` (n,) with constant
    accelerations ``a`` (n,), the speed clipped to [0, v_cap]: shape (n, T)."""
    v0 = np.clip(v0, 0.0, v_cap)
    v_end = np.where(a < 0.0, 0.0, v_cap)
    t_clip = np.divide(v_end - v0, a, out=np.full(a.shape, np.inf), where=a != 0.0)[:, None]
    tc = np.minimum(t[None, :], t_clip)  # (n, T) time spent accelerating
    v0, a, v_end = v0[:, None], a[:, None], v_end[:, None]
    return v0 * tc + 0.5 * a * tc**2 + v_end * (t[None, :] - tc)


def _entry_distance(x: np.ndarray, y: np.ndarray, h: np.ndarray, radius: float) -> np.ndarray:
    """Distance [m] along heading ``h`` from (x, y) to the circle of ``radius`` about (0, 0),
    entering it from outside; ``inf`` when the line does not enter it (all shapes (n,))."""
    pd = x * np.cos(h) + y * np.sin(h)  # [m] p . d, negative when heading inwards
    disc = pd * pd - (x * x + y * y - radius * radius)
    outside = x * x + y * y > radius * radius
    ok = outside & (pd < 0.0) & (disc >= 0.0)
    return np.where(ok, -pd - np.sqrt(np.maximum(disc, 0.0)), np.inf)


def predict_neighbours(
    neighbours: Sequence[VehicleState], cfg: MpcConfig, v_cap: float | None = None
) -> np.ndarray:
    """Positions (n, n_p + 1, 2) [m] of the neighbours at k = 0 .. n_p, along their lanes.

    Ring vehicles (``road`` RING) move counter-clockwise on the circle through their position;
    approaching vehicles straight along their heading until they reach the ring
    (``ring_entry_radius``), then counter-clockwise on it; outlet vehicles straight. Speed:
    constant acceleration (``constant_accel``, speed clipped to [0, v_cap], default v_max) or
    constant (``constant_speed``).
    """
    n = len(neighbours)
    out = np.empty((n, cfg.n_p + 1, 2))
    if n == 0:
        return out
    st = np.array([(nv.x, nv.y, nv.speed, nv.heading, nv.accel) for nv in neighbours])  # (n, 5)
    acc = st[:, 4] if cfg.neighbour_model == "constant_accel" else np.zeros(n)
    s = _travel(st[:, 2], acc, _times(cfg.dt, cfg.n_p), cfg.v_max if v_cap is None else v_cap)
    on_ring = np.array([nv.road is Road.RING for nv in neighbours])
    if on_ring.any():  # on the circle through the current position
        x, y = st[on_ring, 0], st[on_ring, 1]
        r = np.maximum(np.hypot(x, y), 1.0)[:, None]
        ang = np.arctan2(y, x)[:, None] + s[on_ring] / r  # (m, T)
        out[on_ring, :, 0] = r * np.cos(ang)
        out[on_ring, :, 1] = r * np.sin(ang)
    if not on_ring.all():  # straight along the heading ...
        off = np.flatnonzero(~on_ring)
        x, y, h, so = st[off, 0], st[off, 1], st[off, 3], s[off]
        c, sn = np.cos(h), np.sin(h)
        out[off, :, 0] = x[:, None] + so * c[:, None]
        out[off, :, 1] = y[:, None] + so * sn[:, None]
        approach = np.array([neighbours[i].road is Road.APPROACH for i in off])
        re = cfg.ring_entry_radius
        s_in = np.where(approach, _entry_distance(x, y, h, re), np.inf)  # (m,)
        rows, cols = np.nonzero(so > s_in[:, None])
        if rows.size:  # ... and, having reached the ring, counter-clockwise along it
            # (only rows that reach it: s_in is finite there, inf * 0 elsewhere would be NaN)
            s_r, c_r, sn_r = s_in[rows], c[rows], sn[rows]
            ang_in = np.arctan2(y[rows] + s_r * sn_r, x[rows] + s_r * c_r)
            ang = ang_in + (so[rows, cols] - s_r) / re
            out[off[rows], cols, 0] = re * np.cos(ang)
            out[off[rows], cols, 1] = re * np.sin(ang)
    return out


def _ego_reach(speed: float, cfg: MpcConfig) -> tuple[np.ndarray, np.ndarray]:
    """(s_min, s_max) (n_p + 1,) [m]: the least and most the ego can travel by each k."""
    v0, acc = np.array([speed, speed]), np.array([cfg.a_min, cfg.a_max])
    s = _travel(v0, acc, _times(cfg.dt, cfg.n_p), cfg.v_max)
    return s[0], s[1]


def select_neighbours(
    ego: VehicleState, path: PathSpec, neighbours: Sequence[VehicleState], cfg: MpcConfig
) -> tuple[list[int], np.ndarray]:
    """Indices of the neighbours that matter (nearest first, at most ``max_neighbours``) and
    all predicted positions (n, n_p + 1, 2).

    A neighbour matters when, at some k >= 1, it is predicted inside the ego's corridor (laterally
    between the ego's current offset and the path, widened by half the two widths and a margin),
    ahead of the least the ego can travel and within the most it can travel plus the comfort
    distance; and it is not behind the ego in its corridor now, nor behind it on the same approach,
    nor on the ring past where the ego's path leaves it (``path.leave_s``).
    """
    pred = predict_neighbours(neighbours, cfg)
    if not neighbours:
        return [], pred
    origin = (ego.x, ego.y)
    s, lat = path.frenet(pred, origin)  # (n, T) each
    _, ego_lat = path.frenet(np.array([ego.x, ego.y]), origin)
    lo, hi = min(0.0, float(ego_lat)), max(0.0, float(ego_lat))
    widths = np.array([nv.width for nv in neighbours])[:, None]  # (n, 1) [m]
    half = 0.5 * (ego.width + widths) + cfg.corridor_margin
    in_corridor = (lat >= lo - half) & (lat <= hi + half)  # (n, T)
    s_min, s_max = _ego_reach(ego.speed, cfg)
    reach = s_max + cfg.d_safe + cfg.time_gap * cfg.v_max
    ahead = (s > s_min[None, :]) & (s <= reach[None, :])
    behind_now = in_corridor[:, 0] & (s[:, 0] <= 0.0)
    if ego.road is Road.APPROACH:  # behind the ego on its approach, in either lane
        ux, uy = np.cos(ego.heading), np.sin(ego.heading)
        behind_now |= np.array([
            nv.road is Road.APPROACH and nv.arm == ego.arm
            and (nv.x - ego.x) * ux + (nv.y - ego.y) * uy < -1e-6
            for nv in neighbours
        ])  # fmt: skip
    relevant = np.any((in_corridor & ahead)[:, 1:], axis=1) & ~behind_now
    if path.kind is PathKind.RING and np.isfinite(path.leave_s):  # past the ego's exit now
        on_ring = np.array([nv.road is Road.RING and np.hypot(nv.x, nv.y) > 1.0 + 1e-6
                            for nv in neighbours])  # fmt: skip
        lengths = np.array([nv.length for nv in neighbours])
        relevant &= ~(on_ring & (s[:, 0] > path.leave_s + lengths))
    idx = np.flatnonzero(relevant)
    dist = np.hypot(pred[idx, 0, 0] - ego.x, pred[idx, 0, 1] - ego.y)
    chosen = [int(i) for i in idx[np.argsort(dist, kind="stable")][: cfg.max_neighbours]]
    return chosen, pred
