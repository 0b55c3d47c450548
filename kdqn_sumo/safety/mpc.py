"""MPC speed control (paper Sec. V, eqs. 42-44, Alg. 3) with a PID fallback; pure, no SUMO.

The high-level action gives a target speed v*; this module turns it into the ego's longitudinal
acceleration u[0]. One CasADi ``Opti`` problem is built once per controller and turned into a
function (``opti.to_function``); every call only changes its parameters (ego state, v*, the path,
the predicted neighbour positions) and its initial guess (the previous solution, shifted).

Problem (eq. 44, Alg. 3), k = 0 .. N_p - 1, decision variables u(0 .. N_c - 1), u(k) = u(N_c - 1)
after (:meth:`MpcController._build`):

* model, eq. 42 (kinematic bicycle, forward Euler, sampling time dt, wheelbase L)::

      p(k+1) = p(k) + v(k) [cos h(k), sin h(k)] dt
      v(k+1) = v(k) + u(k) dt          (rounded at 0: a braking car stops, _stop_at_zero)
      h(k+1) = h(k) + v(k) tan(delta(k)) dt / L

  with delta(k) from Alg. 3's ``compute_steering`` (in :func:`_rollout_function`): curvature
  feed-forward atan(L kappa) plus a linearised pure-pursuit correction on the lateral and
  heading errors, saturated smoothly inside the delta bounds (so eq. 43's delta bounds hold by
  construction). In SUMO the ego is kept on its lane by SUMO; the steering only makes the
  predicted positions follow the planned lane. Forward Euler on a circle drifts outward (about
  2 m over the horizon at 20 m/s on r = 22 m: half a lane, enough to hide a leader), so h(k) is
  read as the heading held over step k: the heading reference leads the tangent by half a step
  (v dt kappa / 2), which brings the drift below 0.2 m without changing the form of eq. 42;
* constraints, eq. 43: v_min <= v(k) <= v_max, a_min <= u(k) <= a_max, |delta(k)| <= delta_max
  and ||p_EV(k) - p_NV(k)|| >= D_safe for the selected neighbours (hard, as in the paper; no
  slack). The state at k = 1 does not depend on u (eq. 42 is explicit), so the distance
  constraint is imposed for k = 2 .. N_p and checked beforehand for k = 1 (a violation there is
  infeasible at once);
* cost J_c = sum_k (v(k) - v*)^2 + w_d sum_k sum_i phi(d_i(k)) + lambda sum_{k<N_c} u(k)^2.
  The paper's phi(d) = (d - D_safe)^2 rewards being *close* to every neighbour as much as being
  too close (it pulls the ego towards a leader 40 m ahead), so the default is its one-sided form
  phi(d) = min(d - D_comf(k), 0)^2 with D_comf(k) = D_safe + t_gap v(k): a penalty that only acts
  inside a speed-dependent comfort distance; ``distance_cost="paper"`` gives the literal term.

Neighbour motion is the inspector's prediction (:func:`kdqn_sumo.safety.prediction.positions`,
one path model for the inspector, the IDM following, the min-TTC metric and this controller):
each neighbour's front along its lane, through the entry onto the ring, and out at its outlet
where it is known (SUMO's route), at constant acceleration (its last measured one, speed
within [0, v_max]: a braking leader is predicted to stop and stay stopped);
``neighbour_model="constant_speed"`` ignores the acceleration. Only the neighbours that
matter get a constraint (at most ``max_neighbours``, nearest first, :func:`select_neighbours`):
those predicted inside the ego's corridor, ahead of where the ego can be, and not behind it now
(a follower is the follower's business; constraining the ego by it would make the problem
infeasible whenever a follower closes in), nor behind it on its approach in the other lane (it
yields at its own line; its constraint pushed a yielding ego over its line, issue 14).

Timing (numbers in :class:`MpcConfig`): N_p = 10 at the SUMO step of 0.1 s looks only 1 s ahead,
while braking from 20 m/s at 6 m/s^2 takes 3.3 s and 33 m. dt = 0.3 s gives a 3 s look-ahead (a
stop from 18 m/s) and the controller is solved every 3 SUMO steps (sample-and-hold, u held for
one MPC period; :meth:`MpcController.control`), or at once when v* changes.

Solver: the problem is condensed (single shooting: the 5 controls are the only variables, the
states are the rollout of eq. 42), which leaves 5 variables and at most 5 + 10 + 9 M constraints.
It is solved by CasADi's ``sqpmethod`` with the dense active-set QP solver DAQP, exact Hessian
(eigenvalues clipped to keep the QPs convex), ``expand=True``, quiet, warm-started from the
shifted previous solution (primal and dual) and evaluated through ``Function.buffer`` on
preallocated arrays; its functions are compiled by CasADi's JIT where a C compiler is found
(:func:`_jit_options`: the same solutions bit for bit, the solver about 2.5x faster than the
virtual machine on the env's solves). Measured (before the JIT) with
``mpc_scenes.bench_mpc(synthetic_scenes(400, seed=0), repeats=3)`` on this 2-core machine: the whole ``solve()`` call median 0.20 ms, p99 1.1 ms (the solver alone
0.14 / 0.93 ms; cold starts 0.20 / 1.1 ms), 2.6 SQP iterations on average, success 96 %; IPOPT
with its warm-start options on the same problem: median 1.9 ms, p99 6.9 ms, success 97 %. On
2000 other scenes the two agree on all but 3 (two other local optima; one solved by IPOPT only).
qpOASES is as good as DAQP but prints a licence banner that cannot be switched off; qrqp has
50-400 ms outliers; OSQP is inexact (more SQP iterations, 93 %). The failures are infeasible
scenes, IPOPT agreeing. The rest of ``solve()`` (neighbour prediction and selection in numpy, initial guess,
check) uses small CasADi functions (:func:`_distance_functions`, :func:`_candidates_function`)
on the solver's buffers; tests pin them to the plain numpy computations.

The function from ``to_function`` never raises on failure: the solver status is read on every
solve *and* the rollout of the returned plan is checked against eq. 43; a failure, an
infeasible problem or a failed check hands the step to :class:`PidSpeedController` (Alg. 3's
``PID_controller``, on v* as in the paper) and is counted (``MpcController.n_fallbacks``; the env
puts it in ``info["mpc_fallback"]``).
"""

from __future__ import annotations

import functools
import math
import os
import shlex
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np

from kdqn_sumo.safety.control import PidSpeedController, target_speed_acceleration
from kdqn_sumo.safety.inspector import InspectorConfig
from kdqn_sumo.safety.prediction import positions, speed_profile
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.idm import idm_acceleration
from kdqn_sumo.world.records import Road, VehicleState

SolverName = Literal["sqp_daqp", "sqp_qrqp", "sqp_qpoases", "sqp_osqp", "ipopt"]

_FAR = 1.0e4  # [m] where an empty neighbour slot is put (its constraint is then inactive)
_V_EPS = 0.1  # [m/s] smoothing of the stop at v = 0 (see _stop_at_zero)
_SQRT_EPS = 1e-6  # [m^2] inside the distance square root, keeps its derivative finite
_N_CANDIDATES = 10  # [-] initial guesses screened when the warm start is unusable: 9 constant
#   accelerations a_max..a_min and the one towards v* (MpcController._initial_guess)
_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


@dataclass(frozen=True, slots=True)
class MpcConfig:
    """MPC and PID parameters. N_p, N_c and the structure are the paper's (Sec. V); the paper
    leaves the numbers below open, each is chosen here with its reason."""

    dt: float = 0.3  # [s] MPC sampling time: 10 steps = 3 s look-ahead (see module docstring)
    sim_step: float = 0.1  # [s] SUMO step length; dt must be a whole multiple of it
    n_p: int = 10  # [-] prediction horizon N_p (paper)
    n_c: int = 5  # [-] control horizon N_c (paper); u held constant after it
    wheelbase: float = 2.7  # [m] L, typical of a 4.7 m long passenger car (2.6-2.8 m)
    v_min: float = 0.0  # [m/s] no reversing
    v_max: float = 25.0  # [m/s] the network's speed limit (geometry.speed_limit)
    a_min: float = -6.0  # [m/s^2] firm braking, below SUMO's emergency 9 m/s^2
    a_max: float = 3.0  # [m/s^2] the IDM a_max used for the HDVs (idm.IdmConfig)
    delta_max: float = 0.6  # [rad] |delta| bound, ~34 deg, a passenger car's steering lock
    d_safe: float = 8.0  # [m] D_safe, centre to centre: 4.7 m car + 2 m IDM gap + 1.3 m margin
    lam: float = 1.0  # [s^2] lambda, weight of u^2 against (v - v*)^2: a 10 m/s step in ~4 s
    w_dist: float = 1.0  # [1/s^2] weight of the distance term against (v - v*)^2 (paper: 1)
    time_gap: float = 1.0  # [s] comfort distance D_comf = D_safe + time_gap * v (one-sided cost)
    distance_cost: Literal["one_sided", "paper"] = "one_sided"
    max_neighbours: int = 3  # [-] constrained neighbour slots (nearest relevant ones)
    corridor_margin: float = 0.5  # [m] lateral margin beyond half the two widths for relevance
    lookahead_time: float = 0.8  # [s] pure-pursuit look-ahead distance l_d = max(min, time * v)
    lookahead_min: float = 8.0  # [m]
    neighbour_model: Literal["constant_accel", "constant_speed"] = "constant_accel"
    solver: SolverName = "sqp_daqp"
    max_iter: int = 15  # [-] SQP iterations per solve (successes take <= 5; measured)
    tol: float = 1e-6  # [-] solver tolerance (primal and dual)
    check_tol: float = 1e-3  # [m, m/s, m/s^2] tolerance of the independent check of eq. 43
    pid_kp: float = 1.0  # [1/s] PID fallback on speed (Alg. 3), proportional gain
    pid_ki: float = 0.1  # [1/s^2] integral gain
    pid_kd: float = 0.0  # [-] derivative gain: off, the speed error needs no damping here

    def __post_init__(self) -> None:
        if self.dt <= 0.0 or self.sim_step <= 0.0:
            raise ValueError("dt and sim_step must be positive")
        ratio = self.dt / self.sim_step
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"dt ({self.dt} s) must be a whole multiple of sim_step ({self.sim_step} s)"
            )
        if not 1 <= self.n_c <= self.n_p:
            raise ValueError(f"need 1 <= n_c <= n_p, got n_c={self.n_c}, n_p={self.n_p}")
        if not (self.v_min < self.v_max and self.a_min < 0.0 < self.a_max):
            raise ValueError("need v_min < v_max and a_min < 0 < a_max")
        if self.wheelbase <= 0.0 or not 0.0 < self.delta_max < math.pi / 2:
            raise ValueError("need wheelbase > 0 and 0 < delta_max < pi/2")
        if self.d_safe <= 0.0 or self.lam < 0.0 or self.w_dist < 0.0 or self.time_gap < 0.0:
            raise ValueError("need d_safe > 0 and non-negative weights")
        if self.max_neighbours < 1:
            raise ValueError("max_neighbours must be at least 1")
        if self.distance_cost not in ("one_sided", "paper"):
            raise ValueError(f"unknown distance_cost {self.distance_cost!r}")
        if self.neighbour_model not in ("constant_accel", "constant_speed"):
            raise ValueError(f"unknown neighbour_model {self.neighbour_model!r}")
        if self.solver not in ("sqp_daqp", "sqp_qrqp", "sqp_qpoases", "sqp_osqp", "ipopt"):
            raise ValueError(f"unknown solver {self.solver!r}")

    @property
    def hold_steps(self) -> int:
        """SUMO steps per MPC period: u[0] is held this many steps (sample-and-hold)."""
        return round(self.dt / self.sim_step)


# --------------------------------------------------------------------------------------------
# Path the ego follows in the prediction
# --------------------------------------------------------------------------------------------


class PathKind(StrEnum):
    RING = "ring"  # a circle about the roundabout centre (0, 0), driven counter-clockwise
    STRAIGHT = "straight"  # a straight line through (x0, y0) with direction ``heading``


@dataclass(frozen=True, slots=True)
class PathSpec:
    """The planned lane, as the MPC's steering follows it (Alg. 3's ``compute_steering``).

    Build with :meth:`ring` (a ring lane, or the target lane of a lane change) or
    :meth:`straight` (an approach or outlet arm). A line runs on
    straight: on an approach, switch to the ring lane once the ego is about to enter it (within
    about v N_p dt), or the prediction crosses the ring.
    """

    kind: PathKind
    radius: float = 0.0  # [m] RING: centre-line radius
    x0: float = 0.0  # [m] STRAIGHT: a point of the line
    y0: float = 0.0  # [m]
    heading: float = 0.0  # [rad] STRAIGHT: direction of travel, 0 = +x, counter-clockwise
    # [m] RING: how far ahead of the ego (along the circle) its route leaves the ring lane, at
    # its exit; the ring's vehicles farther ahead than that are not on its path.
    leave_s: float = math.inf

    def __post_init__(self) -> None:
        if self.kind is PathKind.RING and self.radius <= 0.0:
            raise ValueError(f"a ring path needs a positive radius, got {self.radius} m")
        if not self.leave_s >= 0.0:
            raise ValueError(f"leave_s must be non-negative, got {self.leave_s} m")

    @classmethod
    def ring(cls, radius: float, leave_s: float = math.inf) -> PathSpec:
        return cls(PathKind.RING, radius=float(radius), leave_s=float(leave_s))

    @classmethod
    def straight(cls, x0: float, y0: float, heading: float) -> PathSpec:
        return cls(PathKind.STRAIGHT, x0=float(x0), y0=float(y0), heading=float(heading))

    @property
    def curvature(self) -> float:
        """kappa [1/m], positive to the left."""
        return 1.0 / self.radius if self.kind is PathKind.RING else 0.0

    def as_parameter(self) -> np.ndarray:
        """(5,) [is_ring, radius, x0, y0, heading], the form the CasADi model takes."""
        if self.kind is PathKind.RING:
            return np.array([1.0, self.radius, 0.0, 0.0, 0.0])
        return np.array([0.0, 1.0, self.x0, self.y0, self.heading])

    def frenet(self, xy: np.ndarray, origin: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Path coordinates of points ``xy`` (..., 2) [m] relative to ``origin``'s projection.

        Returns ``(s, lat)``: ``s`` [m] the distance along the path from ``origin`` (ring: in
        (-pi/2, 3 pi/2] times the radius, so up to three quarters of the ring count as ahead),
        ``lat`` [m] the signed offset from the path, positive to the left.
        """
        if self.kind is PathKind.RING:
            ang = np.arctan2(xy[..., 1], xy[..., 0])
            d = np.mod(ang - math.atan2(origin[1], origin[0]) + 0.5 * math.pi, 2 * math.pi)
            s = (d - 0.5 * math.pi) * self.radius
            lat = self.radius - np.hypot(xy[..., 0], xy[..., 1])
            return s, lat
        c, sn = math.cos(self.heading), math.sin(self.heading)
        s = (xy[..., 0] - origin[0]) * c + (xy[..., 1] - origin[1]) * sn
        lat = -(xy[..., 0] - self.x0) * sn + (xy[..., 1] - self.y0) * c
        return s, lat


def lookahead_gains(speed: float, cfg: MpcConfig) -> tuple[float, float]:
    """(k_lat [rad/m], k_head [-]) of the linearised pure pursuit, l_d = max(min, time * v).

    Pure pursuit delta = atan(2 L sin(alpha) / l_d), linearised about the path: delta_fb =
    -(2L/l_d^2) e_lat - (2L/l_d) e_head, which gives the lateral error (in path length) a natural
    frequency sqrt(2)/l_d and damping 0.71; l_d >= 2.7 v dt keeps the Euler steps stable.
    """
    ld = max(cfg.lookahead_min, cfg.lookahead_time * max(speed, 0.0))
    L = cfg.wheelbase
    return 2.0 * L / ld**2, 2.0 * L / ld


# --------------------------------------------------------------------------------------------
# The model (eq. 42) and the problem (eqs. 43-44, J_c), in CasADi
# --------------------------------------------------------------------------------------------


def _stop_at_zero(v: ca.SX) -> ca.SX:
    """max(v, 0) [m/s], smoothed: brakes stop a car, they do not reverse it.

    With the input held after N_c, a plain v(k+1) = v(k) + u dt must keep the held (braking)
    input small enough for v to stay >= 0 up to N_p, so a stop behind a stopped car looks
    infeasible when it is not (from 15 m/s, a car stopped 30 m ahead). 0.5 (v + sqrt(v^2 +
    eps^2)), eps = 0.1 m/s, is within eps/2 = 0.05 m/s of max(v, 0) (0.0025 m/s above 1 m/s)
    and smooth; measured on the synthetic scenes, a plain max() kink or a C1 ramp stall the
    SQP on 1-3 % of the solves (stop-and-go behind a leader), this one does not. v >= 0 then
    holds by construction.
    """
    return 0.5 * (v + ca.sqrt(v * v + _V_EPS**2))


def _rollout_function(cfg: MpcConfig) -> ca.Function:
    """``rollout(x0[4], u[n_c], path[5], gains[2]) -> (X[4, n_p+1], delta[1, n_p])``.

    x0 = (x [m], y [m], v [m/s], h [rad]) measured; X's columns are the predicted states at
    k = 0 .. n_p (eq. 42), delta(k) [rad] the steering of Alg. 3's ``compute_steering``.
    """
    x0 = ca.SX.sym("x0", 4)
    u = ca.SX.sym("u", cfg.n_c)
    path = ca.SX.sym("path", 5)
    gains = ca.SX.sym("gains", 2)
    is_ring, radius, px, py, psi = ca.vertsplit(path)
    k_lat, k_head = ca.vertsplit(gains)
    dt, L = cfg.dt, cfg.wheelbase
    kappa = is_ring / radius  # [1/m]
    ff = ca.atan(L * kappa)  # [rad] steady steering on the path's curvature
    # [rad] steering left for the feedback, > 0 on any radius above L / tan(delta_max)
    room = cfg.delta_max - ca.fabs(ff)

    x, y, v, h = ca.vertsplit(x0)
    h = h + 0.5 * v * dt * kappa  # heading held over step 0 (midpoint reading, see docstring)
    cols = [ca.vertcat(x, y, v, h)]
    deltas = []
    for k in range(cfg.n_p):
        # compute_steering: errors with respect to the path (ring or line, selected by is_ring;
        # on a line the ring terms are evaluated far from the centre, where they are smooth,
        # since 0 * NaN from a derivative at the centre would still be NaN)
        xr = x + (1 - is_ring) * _FAR
        e_ring = radius - ca.sqrt(xr * xr + y * y)
        e_line = -(x - px) * ca.sin(psi) + (y - py) * ca.cos(psi)
        e_lat = is_ring * e_ring + (1 - is_ring) * e_line
        tangent = is_ring * (ca.atan2(y, xr) + 0.5 * math.pi) + (1 - is_ring) * psi
        ref = tangent + 0.5 * v * dt * kappa
        e_head = ca.atan2(ca.sin(h - ref), ca.cos(h - ref))
        fb = -k_lat * e_lat - k_head * e_head
        delta = ff + room * ca.tanh(fb / room)  # |delta| < delta_max by construction
        uk = u[min(k, cfg.n_c - 1)]
        x, y, v, h = (
            x + v * ca.cos(h) * dt,
            y + v * ca.sin(h) * dt,
            _stop_at_zero(v + uk * dt),
            h + v * ca.tan(delta) * dt / L,
        )
        cols.append(ca.vertcat(x, y, v, h))
        deltas.append(delta)
    return ca.Function(
        "rollout",
        [x0, u, path, gains],
        [ca.horzcat(*cols), ca.horzcat(*deltas)],
        ["x0", "u", "path", "gains"],
        ["X", "delta"],
    )


def _distance_functions(rollout: ca.Function, cfg: MpcConfig) -> tuple[ca.Function, ca.Function]:
    """The reductions of :meth:`MpcController._margin` and ``_check`` in CasADi (hypot is the
    C library's, as numpy's; min and max are exact): one call instead of a dozen numpy ones.

    ``margin(x0, u, path, gains, nb) -> [d[M], total]``: least distance of the rollout of u to
    each slot over k = 2..n_p; ``check(u, X, delta, nb) -> [bounds[5], d[M], total]``: min and
    max of u, of v(k) over k = 1..n_p and max |delta|, least distance to each slot over
    k = 1..n_p. ``total`` sums every number the reductions read: not finite, they would pass
    over a NaN (CasADi's fmin) where numpy's propagate it, and the caller uses numpy instead.
    """
    M, n_p = cfg.max_neighbours, cfg.n_p
    x0, u = ca.SX.sym("x0", 4), ca.SX.sym("u", cfg.n_c)
    path, gains = ca.SX.sym("path", 5), ca.SX.sym("gains", 2)
    nb = ca.SX.sym("nb", 2 * M, n_p)

    def least(X: ca.SX, k0: int) -> list[ca.SX]:  # X (4, n_p + 1); k = k0 .. n_p
        return [
            ca.mmin(ca.hypot(X[0, k0:] - nb[2 * j, k0 - 1 :], X[1, k0:] - nb[2 * j + 1, k0 - 1 :]))
            for j in range(M)
        ]

    X, _ = rollout(x0, u, path, gains)
    total = ca.sum1(ca.sum2(X[0:2, 2:])) + ca.sum1(ca.sum2(nb[:, 1:]))
    margin = ca.Function("margin", [x0, u, path, gains, nb], [ca.vertcat(*least(X, 2), total)])
    X = ca.SX.sym("X", 4, n_p + 1)
    delta = ca.SX.sym("delta", 1, n_p)
    v = X[2, 1:]
    bounds = ca.vertcat(ca.mmin(u), ca.mmax(u), ca.mmin(v), ca.mmax(v), ca.mmax(ca.fabs(delta)))
    total = ca.sum1(u) + ca.sum1(ca.sum2(X[:, 1:])) + ca.sum2(delta) + ca.sum1(ca.sum2(nb))
    check = ca.Function("check", [u, X, delta, nb], [ca.vertcat(bounds, *least(X, 1), total)])
    return margin, check


def _candidates_function(rollout: ca.Function, cfg: MpcConfig) -> ca.Function:
    """``candidates(x0, path, gains, nb, e) -> (U[n_c, m], d[M, m], total)``, e = (speed,
    a_goal, v_min, v_max, a_min, a_max): the m = _N_CANDIDATES initial guesses of
    :meth:`MpcController._initial_guess` as :func:`constant_profiles` computes them (the same
    operations; the bounds are inputs, as the config's of the moment, and so that CasADi does
    not turn 0 - v into -v), and their margins as ``margin`` of :func:`_distance_functions`
    (``total``: see there)."""
    M, n_p, n_c = cfg.max_neighbours, cfg.n_p, cfg.n_c
    x0, path, gains = ca.SX.sym("x0", 4), ca.SX.sym("path", 5), ca.SX.sym("gains", 2)
    nb = ca.SX.sym("nb", 2 * M, n_p)
    e = ca.SX.sym("e", 6)
    speed, a_goal, v_min, v_max, a_min, a_max = ca.vertsplit(e)
    accels = [*np.linspace(cfg.a_max, cfg.a_min, _N_CANDIDATES - 1).tolist(), a_goal]
    plans, dists, total = [], [], ca.sum1(ca.sum2(nb[:, 1:]))
    for acc in accels:
        v, us = speed, []
        for k in range(n_c):
            span = cfg.dt * (1 if k < n_c - 1 else n_p - n_c + 1)
            lo = ca.fmax(a_min, (v_min - v) / span)
            hi = ca.fmin(a_max, (v_max - v) / span)
            us.append(ca.fmin(ca.fmax(acc, lo), hi))
            v = v + us[-1] * cfg.dt
        X, _ = rollout(x0, ca.vertcat(*us), path, gains)
        plans.append(ca.vertcat(*us))
        dists.append(
            ca.vertcat(
                *[
                    ca.mmin(ca.hypot(X[0, 2:] - nb[2 * j, 1:], X[1, 2:] - nb[2 * j + 1, 1:]))
                    for j in range(M)
                ]
            )
        )
        total += ca.sum1(ca.sum2(X[0:2, 2:]))
    return ca.Function(
        "candidates", [x0, path, gains, nb, e], [ca.horzcat(*plans), ca.horzcat(*dists), total]
    )


# The solver's functions (the NLP's and its derivatives', evaluated at every SQP iteration) are
# compiled to C by CasADi's JIT (gcc -O1) when a C compiler is found; the object file is cached
# (_jit_cc.py: the first build compiles for 5-10 s here, later ones load it in ~0.5 s) and each
# configuration is built once per process (_SOLVERS). The compiled code does the same
# floating-point operations in the same order as CasADi's virtual machine: the solutions are the
# same bit for bit (checked on 1,800 recorded and synthetic solves and on the fixed-seed runs);
# the solver is about 2.5x faster. KDQN_MPC_JIT=0 switches it off.
_SOLVERS: dict[tuple[MpcConfig, bool], ca.Function] = {}  # by (configuration, JIT on)


def _jit_options(directory: str) -> dict[str, Any] | None:
    """CasADi's JIT options for the solver, its files in ``directory`` (removed by the caller
    once the library is loaded), or None (switched off, or no C compiler)."""
    if os.environ.get("KDQN_MPC_JIT", "1") == "0":
        return None
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    wrapper = Path(__file__).with_name("_jit_cc.py")  # the compiler with a cache of its objects
    compiler = " ".join(shlex.quote(str(a)) for a in (sys.executable, wrapper, cc))
    return {
        "jit": True,
        "compiler": "shell",
        "jit_name": "mpc_solver",
        "jit_cleanup": False,
        "jit_temp_suffix": False,  # the same source each time (the cache's key)
        "jit_options": {
            "compiler": compiler,
            "flags": ["-O1"],
            "directory": directory + os.sep,
            "cleanup": False,
        },
    }


def _solver_options(cfg: MpcConfig) -> tuple[str, dict[str, Any]]:
    """``nlpsol`` plugin and options for ``cfg.solver``: quiet, expanded to SX, never raising."""
    common: dict[str, Any] = {
        "expand": True,
        "print_time": False,
        "error_on_fail": False,
        # a NaN in a derivative (the solver then fails and the PID takes over, counted) is not
        # printed: the status is checked on every solve
        "show_eval_warnings": False,
    }
    if cfg.solver == "ipopt":
        return "ipopt", common | {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": 100,
            "ipopt.tol": cfg.tol,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.mu_init": 1e-3,
        }
    qpsol = cfg.solver.removeprefix("sqp_")
    qp_opts: dict[str, Any] = {"error_on_fail": False}
    if qpsol == "qpoases":
        qp_opts |= {"printLevel": "none", "sparse": False}
    elif qpsol == "qrqp":
        qp_opts |= {"print_iter": False, "print_header": False, "print_info": False}
    elif qpsol == "osqp":
        qp_opts |= {
            "osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7},
            "warm_start_primal": True,
        }
    return "sqpmethod", common | {
        "qpsol": qpsol,
        "qpsol_options": qp_opts,
        "hessian_approximation": "exact",
        "convexify_strategy": "eigen-clip",
        "min_step_size": 0.0,
        "max_iter": cfg.max_iter,
        "tol_pr": cfg.tol,
        "tol_du": cfg.tol,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
    }


# --------------------------------------------------------------------------------------------
# Neighbour prediction and selection
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def _times(dt: float, n_p: int) -> np.ndarray:
    """(n_p + 1,) [s] the prediction instants k dt (shared, do not modify)."""
    return np.arange(n_p + 1) * dt


def _ego_reach(speed: float, cfg: MpcConfig) -> tuple[np.ndarray, np.ndarray]:
    """(s_min, reach) (n_p + 1,) [m] at k dt: the least the ego can travel (braking at a_min to
    a stop), and the most (a_max up to v_max) plus D_safe and the comfort distance."""
    t = _times(cfg.dt, cfg.n_p)
    v0 = np.full(2, min(max(speed, 0.0), cfg.v_max))
    s, _ = speed_profile(v0, np.array([0.0, cfg.v_max]), np.full(2, cfg.a_max),
                         np.full(2, -cfg.a_min), t)  # fmt: skip
    return s[0], s[1] + cfg.d_safe + cfg.time_gap * cfg.v_max


def select_neighbours(
    ego: VehicleState,
    path: PathSpec,
    neighbours: Sequence[VehicleState],
    tracks: np.ndarray,
    cfg: MpcConfig,
) -> list[int]:
    """Indices of the neighbours that matter, nearest first, at most ``max_neighbours``.

    ``tracks`` (N, n_p + 1) are their predicted positions ``x + i y`` [m] at k dt
    (:meth:`MpcController.predict`). A neighbour matters when, at some k >= 1, it is predicted
    inside the ego's corridor (laterally between the ego's current offset and the path, widened
    by half the two widths and a margin), ahead of the least the ego can travel and within the
    most it can travel plus the comfort distance; and it is not behind the ego in its corridor
    now (a follower is the follower's business), nor behind it on the same approach (in either
    lane: it yields at its own line, and constraining it would push a yielding ego over its
    line), nor on the ring past where the ego's path leaves it (``path.leave_s``).
    """
    if not neighbours:
        return []
    origin = (ego.x, ego.y)
    s, lat = path.frenet(np.stack([tracks.real, tracks.imag], axis=-1), origin)  # (N, K) each
    _, ego_lat = path.frenet(np.array([ego.x, ego.y]), origin)
    lo, hi = min(0.0, float(ego_lat)), max(0.0, float(ego_lat))
    widths = np.array([nv.width for nv in neighbours], dtype=float)[:, None]
    half = 0.5 * (ego.width + widths) + cfg.corridor_margin
    in_corridor = (lat >= lo - half) & (lat <= hi + half)
    s_min, reach = _ego_reach(ego.speed, cfg)
    ahead = (s > s_min) & (s <= reach)
    out = in_corridor[:, 0] & (s[:, 0] <= 0.0)  # behind the ego in its corridor now
    if ego.road is Road.APPROACH:  # behind it on its approach, in either lane
        ux, uy = math.cos(ego.heading), math.sin(ego.heading)
        out |= np.array([
            nv.road is Road.APPROACH and nv.arm == ego.arm
            and (nv.x - ego.x) * ux + (nv.y - ego.y) * uy < 0.0
            for nv in neighbours
        ])  # fmt: skip
    if path.kind is PathKind.RING and math.isfinite(path.leave_s):  # past the ego's exit now
        out |= np.array(
            [nv.road is Road.RING and s0 > path.leave_s + nv.length
             for nv, s0 in zip(neighbours, s[:, 0].tolist(), strict=True)]
        )  # fmt: skip
    idx = np.flatnonzero(np.any((in_corridor & ahead)[:, 1:], axis=1) & ~out)
    dist = np.abs(tracks[idx, 0] - complex(ego.x, ego.y))
    return idx[np.argsort(dist, kind="stable")][: cfg.max_neighbours].tolist()


def _constant_profile(speed: float, accel: float, cfg: MpcConfig) -> list[float]:
    """:func:`constant_profiles` of one acceleration, in plain floats."""
    v, out = float(speed), []
    for k in range(cfg.n_c):
        span = cfg.dt * (1 if k < cfg.n_c - 1 else cfg.n_p - cfg.n_c + 1)
        lo = max(cfg.a_min, (cfg.v_min - v) / span)
        hi = min(cfg.a_max, (cfg.v_max - v) / span)
        u = min(max(accel, lo), hi)
        out.append(u)
        v = v + u * cfg.dt
    return out


def constant_profiles(speed: float, accels: np.ndarray, cfg: MpcConfig) -> np.ndarray:
    """Control sequences (m, n_c) [m/s^2] that hold each acceleration of ``accels`` (m,) as far
    as the speed bounds allow (the last move is held to k = n_p, so it is limited over that
    whole stretch): within eq. 43's u and v bounds whenever ``speed`` is."""
    v = np.full(accels.shape, float(speed))
    out = np.empty((accels.size, cfg.n_c))
    for k in range(cfg.n_c):
        span = cfg.dt * (1 if k < cfg.n_c - 1 else cfg.n_p - cfg.n_c + 1)  # [s] this move lasts
        lo = np.maximum(cfg.a_min, (cfg.v_min - v) / span)
        hi = np.minimum(cfg.a_max, (cfg.v_max - v) / span)
        u = np.minimum(np.maximum(accels, lo), hi)
        out[:, k] = u
        v = v + u * cfg.dt
    return out


# --------------------------------------------------------------------------------------------
# The controller
# --------------------------------------------------------------------------------------------


class _Buffered:
    """A CasADi function evaluated in place on preallocated numpy arrays (``Function.buffer``):
    no argument conversion per call, which is most of a call's cost at this size."""

    def __init__(self, f: ca.Function) -> None:
        self.function = f
        self._buf, self._eval = f.buffer()
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]  # nonzeros, column-major
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, arr in enumerate(self.args):
            self._buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self.res):
            self._buf.set_res(i, memoryview(arr))

    def share_arg(self, i: int, arr: np.ndarray) -> None:
        """Read input ``i`` from ``arr`` instead (contiguous, of its size: a view of a larger
        buffer, another function's input buffer); the caller keeps ``arr`` alive."""
        if arr.shape != self.args[i].shape or not arr.flags.c_contiguous:
            raise ValueError(f"input {i}: cannot share an array of shape {arr.shape}")
        self.args[i] = arr
        self._buf.set_arg(i, memoryview(arr))

    def share_res(self, i: int, arr: np.ndarray) -> None:
        """Write output ``i`` into ``arr`` instead (as :meth:`share_arg`)."""
        if arr.shape != self.res[i].shape or not arr.flags.c_contiguous:
            raise ValueError(f"output {i}: cannot share an array of shape {arr.shape}")
        self.res[i] = arr
        self._buf.set_res(i, memoryview(arr))

    def __call__(self) -> int:
        """Evaluate; the return code (0 on success)."""
        self._eval()
        return int(self._buf.ret())

    def evaluate(self) -> None:
        """Evaluate, when the return code does not matter."""
        self._eval()

    def stats(self) -> dict[str, Any]:
        return self._buf.stats()


@dataclass(frozen=True, slots=True, eq=False)
class MpcResult:
    """One control decision."""

    u: float  # [m/s^2] acceleration to apply (u[0] of the MPC, or the PID's)
    fallback: bool  # the PID drove this step (solver failure, infeasibility, failed check)
    status: str  # solver return status, or why the solver was not used / its result rejected
    solve_ms: float  # [ms] wall time of the whole solve() call (prediction, selection, solver)
    solver_ms: float  # [ms] wall time of the NLP solver alone (0 when it was not called)
    u_plan: np.ndarray  # (n_c,) [m/s^2] planned controls (the PID command repeated on fallback)
    states: np.ndarray  # (n_p + 1, 4) ego (x [m], y [m], v [m/s], h [rad]), k = 0..n_p, predicted
    #   under u_plan (the PID's command on a fallback)
    delta: np.ndarray  # (n_p,) [rad] predicted steering
    min_distance: float  # [m] least distance of ``states`` to a constrained neighbour, k = 1..n_p
    neighbours: tuple[str, ...]  # ids of the constrained neighbours, nearest first
    iterations: int  # solver iterations (0 when not solved)
    held: bool = False  # True when control() returned the previous result (sample-and-hold)


class MpcController:
    """The MPC of Alg. 3, built once; :meth:`solve` per MPC period, :meth:`reset` per episode.

    Usage in the env: ``r = mpc.control(ego, v_target, neighbours, path)`` every SUMO step and
    apply ``r.u`` (sample-and-hold, see :meth:`control`); a solve that fell back has
    ``r.fallback and not r.held``; :attr:`n_fallbacks` counts them, :attr:`n_solves` all solves.
    """

    def __init__(
        self,
        cfg: MpcConfig | None = None,
        geometry: RoundaboutGeometry | None = None,
        prediction: InspectorConfig | None = None,
    ) -> None:
        """``geometry`` and ``prediction`` (the inspector's configuration: its path model) are
        what :meth:`predict` predicts the neighbours with; default the standard roundabout."""
        self.cfg = cfg or MpcConfig()
        self.geometry = geometry or RoundaboutGeometry()
        self.prediction = prediction or InspectorConfig()
        cfg = self.cfg
        M, n_p = cfg.max_neighbours, cfg.n_p
        rollout = _rollout_function(cfg)
        key = (cfg, os.environ.get("KDQN_MPC_JIT", "1") != "0")
        solver = _SOLVERS.get(key)
        if solver is None:  # (built once per configuration and process: the JIT compiles it)
            solver = _SOLVERS[key] = self._build(rollout)
        self._solver = _Buffered(solver)
        # the solver's inputs (x0, v*, path, gains, nb, w, u0, lam0): x0 (4), v* (1), path (5)
        # and gains (2) in one buffer, set in one go; views of nb (2M, n_p) (writing them sets
        # the input): its slot rows (M, n_p)
        self._small_in = np.zeros(12)
        for i, (lo, hi) in enumerate(((0, 4), (4, 5), (5, 10), (10, 12))):
            self._solver.share_arg(i, self._small_in[lo:hi])
        a, r = self._solver.args, self._solver.res
        self._in_nb = a[4].reshape((2 * M, n_p), order="F")
        assert np.shares_memory(self._in_nb, a[4])
        self._nb_x, self._nb_y = self._in_nb[0::2], self._in_nb[1::2]
        # functions that read the solver's buffers (x0, path, gains, nb; its solution)
        self._rollout = _Buffered(rollout)  # the fallback's prediction
        margin, check = _distance_functions(rollout, cfg)
        self._margin1 = _Buffered(margin)  # an initial guess's D_safe
        self._cands = _Buffered(_candidates_function(rollout, cfg))  # and all candidates'
        self._checker = _Buffered(check)  # eq. 43 on the solution
        self._checker_pid = _Buffered(check)  # and on the fallback's plan
        for f in (self._rollout, self._margin1):
            for i in (0, 2, 3):
                f.share_arg(i, a[i])
        self._margin1.share_arg(4, a[4])
        for i, arr in enumerate((a[0], a[2], a[3], a[4])):  # x0, path, gains, nb
            self._cands.share_arg(i, arr)
        ro_a, ro_r = self._rollout.args, self._rollout.res
        for i, (arr, arr_pid) in enumerate(
            zip((r[0], r[2], r[3], a[4]), (ro_a[1], ro_r[0], ro_r[1], a[4]), strict=True)
        ):  # u, X, delta, nb
            self._checker.share_arg(i, arr)
            self._checker_pid.share_arg(i, arr_pid)
        # [m/s^2] the constant accelerations of the initial guesses (+ the one towards v*)
        self._accel_list = np.linspace(cfg.a_max, cfg.a_min, _N_CANDIDATES - 1).tolist()
        self.pid = PidSpeedController.from_config(cfg)
        self.n_solves = 0
        self.n_fallbacks = 0
        self._warm_u: np.ndarray | None = None
        self._warm_lam: np.ndarray | None = None
        self._held: MpcResult | None = None
        self._held_target: float | None = None
        self._steps_since_solve = 0
        self._constrained: tuple[PathSpec | None, list[VehicleState]] = (None, [])

    # -- building ----------------------------------------------------------------------------

    def _build(self, rollout: ca.Function) -> ca.Function:
        """The Opti problem of Alg. 3 as ``mpc(x0, v*, path, gains, nb, w, u0, lam0) ->
        (u, lam_g, X, delta)``: nb (2M, n_p) [m] neighbour positions at k = 1..n_p (rows 2i,
        2i+1 for slot i), w (M,) 1 for a used slot and 0 for an empty one, u0 and lam0 the
        initial guess; X (4, n_p + 1) and delta (1, n_p) the rollout of the solution."""
        cfg = self.cfg
        M, n_p = cfg.max_neighbours, cfg.n_p
        opti = ca.Opti()
        u = opti.variable(cfg.n_c)
        x0 = opti.parameter(4)
        v_ref = opti.parameter()
        path = opti.parameter(5)
        gains = opti.parameter(2)
        nb = opti.parameter(2 * M, n_p)
        w = opti.parameter(M)
        X, delta = rollout(x0, u, path, gains)
        xs, ys, vs = X[0, 1:], X[1, 1:], X[2, 1:]  # (1, n_p) each, k = 1..n_p
        J = ca.sumsqr(vs - v_ref)
        comfort = cfg.d_safe + cfg.time_gap * vs  # (1, n_p) [m]
        for i in range(M):
            d = ca.sqrt((xs - nb[2 * i, :]) ** 2 + (ys - nb[2 * i + 1, :]) ** 2 + _SQRT_EPS)
            if cfg.distance_cost == "paper":
                J += cfg.w_dist * w[i] * ca.sumsqr(d - cfg.d_safe)
            else:
                J += cfg.w_dist * w[i] * ca.sumsqr(ca.fmin(d - comfort, 0.0))
            if n_p > 1:
                opti.subject_to(d[1:] >= cfg.d_safe)  # eq. 43, k = 2..n_p (k = 1 checked before)
        J += cfg.lam * ca.sumsqr(u)
        opti.subject_to(opti.bounded(cfg.a_min, u, cfg.a_max))  # eq. 43
        opti.subject_to(vs <= cfg.v_max)  # eq. 43
        if cfg.v_min > 0.0:  # v >= 0 holds by the model (see _rollout_function)
            opti.subject_to(vs >= cfg.v_min)
        opti.minimize(J)
        name, opts = _solver_options(cfg)
        args = ("mpc", [x0, v_ref, path, gains, nb, w, u, opti.lam_g], [u, opti.lam_g, X, delta])
        with tempfile.TemporaryDirectory(prefix="kdqn_mpc_jit_") as tmp:
            jit = _jit_options(tmp)
            try:
                cwd = os.getcwd()
            except OSError:  # (the working directory is gone: no JIT, it could not come back)
                jit = None
            if jit is not None:
                opti.solver(name, opts | jit)
                try:
                    # CasADi writes its source file into the working directory (a process-wide
                    # setting: no other thread of this package writes files meanwhile)
                    os.chdir(tmp)
                    return opti.to_function(*args)  # (the loaded library outlives its file)
                except RuntimeError:  # no working C compiler after all: the virtual machine
                    pass
                finally:
                    os.chdir(cwd)
        opti.solver(name, opts)
        return opti.to_function(*args)

    # -- episode state -----------------------------------------------------------------------

    def reset(self) -> None:
        """New episode: forget the warm start, the held command and the PID state."""
        self._warm_u = None
        self._warm_lam = None
        self._held = None
        self._held_target = None
        self._steps_since_solve = 0
        self.pid.reset()

    @property
    def has_warm_start(self) -> bool:
        return self._warm_u is not None

    # -- control -----------------------------------------------------------------------------

    def will_solve(self, v_target: float) -> bool:
        """Whether :meth:`control` solves at this step (so the caller reads fresh neighbours)."""
        return (
            self._held is None
            or self._steps_since_solve >= self.cfg.hold_steps
            or self._held_target != v_target
        )

    def control(
        self,
        ego: VehicleState,
        v_target: float,
        neighbours: Sequence[VehicleState],
        path: PathSpec,
    ) -> MpcResult:
        """Call once per SUMO step: re-solves every ``hold_steps`` steps (or at once when v*
        changes or nothing is held) and otherwise returns the held result (``held=True``)."""
        if (
            self._held is not None
            and self._steps_since_solve < self.cfg.hold_steps
            and self._held_target == v_target
        ):
            self._steps_since_solve += 1
            return _as_held(self._held)
        result = self.solve(ego, v_target, neighbours, path)
        self._held, self._held_target, self._steps_since_solve = result, v_target, 1
        return result

    def solve(
        self,
        ego: VehicleState,
        v_target: float,
        neighbours: Sequence[VehicleState],
        path: PathSpec,
    ) -> MpcResult:
        """Solve the MPC once for the current state (Alg. 3); the PID takes over on failure.

        Warm start: the previous solution shifted by one MPC period (primal and dual), when it
        still keeps D_safe (see :meth:`_initial_guess`).
        """
        t0 = time.perf_counter()
        cfg = self.cfg
        chosen = self._set_inputs(ego, v_target, neighbours, path)
        ids = tuple([neighbours[i].id for i in chosen])
        self._constrained = (path, [neighbours[i] for i in chosen])  # (for _fallback)
        n_used, ex, ey, speed = len(chosen), ego.x, ego.y, ego.speed
        a = self._solver.args

        # p(1) does not depend on u (eq. 42 is explicit): a violation there cannot be repaired.
        h_mid = ego.heading + 0.5 * speed * cfg.dt * path.curvature
        p1x = ex + speed * math.cos(h_mid) * cfg.dt
        p1y = ey + speed * math.sin(h_mid) * cfg.dt
        p1 = a[4][: 2 * n_used].tolist()  # the neighbours at k = 1
        if (
            n_used
            and min([math.hypot(p1x - p1[2 * j], p1y - p1[2 * j + 1]) for j in range(n_used)])
            < cfg.d_safe - cfg.check_tol
        ):
            return self._fallback(ego, v_target, ids, n_used, t0, "infeasible_now", 0)

        u_init, lam_init = self._initial_guess(speed, v_target, n_used)
        a[6][:] = u_init
        a[7][:] = 0.0 if lam_init is None else lam_init
        t_solver = time.perf_counter()
        ret = self._solver()
        solver_ms = (time.perf_counter() - t_solver) * 1e3
        stats = self._solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iters = int(stats.get("iter_count", 0))
        r = self._solver.res
        u_sol = r[0].copy()
        if ret != 0 or status not in _SUCCESS or not all(map(math.isfinite, u_sol.tolist())):
            return self._fallback(ego, v_target, ids, n_used, t0, status, iters, solver_ms)
        states = r[2].reshape((4, cfg.n_p + 1), order="F").T.copy()  # (n_p + 1, 4)
        delta = r[3].copy()  # (n_p,)
        dmin, ok = self._check_by(self._checker, u_sol, states, delta, n_used)
        if not ok:
            return self._fallback(
                ego, v_target, ids, n_used, t0, f"check_failed:{status}", iters, solver_ms
            )
        self._warm_u = u_sol
        self._warm_lam = r[1].copy()
        self.pid.reset()  # a later fallback starts from a clean PID
        self.n_solves += 1
        return MpcResult(
            u=float(u_sol[0]),
            fallback=False,
            status=status,
            solve_ms=(time.perf_counter() - t0) * 1e3,
            solver_ms=solver_ms,
            u_plan=u_sol,
            states=states,
            delta=delta,
            min_distance=dmin,
            neighbours=ids,
            iterations=iters,
        )

    def predict(
        self,
        neighbours: Sequence[VehicleState],
        ego: VehicleState | None = None,
        path: PathSpec | None = None,
    ) -> np.ndarray:
        """The neighbours' positions ``x + i y`` [m] at k dt, k = 0 .. n_p, shape (N, n_p + 1),
        by the inspector's path model (:func:`kdqn_sumo.safety.prediction.positions`: along
        their lanes and out at their outlets): at constant acceleration (their last measured
        one, speed within [0, v_max]: a braking vehicle stops and stays stopped), or at constant
        speed with ``neighbour_model="constant_speed"``.

        With the ``ego`` and a ring ``path``, a neighbour that leaves by the ego's own outlet is
        predicted in the ego's frame, on round the ring as the ego's model is (its path is its
        ring lane): the two turn off at the same place, and the one ahead stays ahead (predicted
        leaving, it left the ego's corridor, and the ego ran into it in the exit).
        """
        cfg = self.cfg
        if ego is not None and path is not None and path.kind is PathKind.RING:
            if ego.exit_arm is not None:
                neighbours = [
                    replace(nv, exit_arm=None) if nv.exit_arm == ego.exit_arm else nv
                    for nv in neighbours
                ]
        v0 = np.clip(np.array([nv.speed for nv in neighbours], dtype=float), 0.0, cfg.v_max)
        if cfg.neighbour_model == "constant_accel":
            a = np.array([nv.accel for nv in neighbours], dtype=float)
        else:
            a = np.zeros(len(neighbours))
        v_end = np.where(a < 0.0, 0.0, np.where(a > 0.0, cfg.v_max, v0))
        t = _times(cfg.dt, cfg.n_p)
        return positions(neighbours, self.geometry, self.prediction, t, v0, a, v_end)

    def _set_inputs(
        self,
        ego: VehicleState,
        v_target: float,
        neighbours: Sequence[VehicleState],
        path: PathSpec,
    ) -> list[int]:
        """Set the solver's inputs but the initial guess: x0, v*, path, gains and, for the
        neighbours :func:`select_neighbours` chooses (returned), nb and w (an empty slot is
        far away, weight 0)."""
        cfg = self.cfg
        chosen: list[int] = []
        if neighbours:
            tracks = self.predict(neighbours, ego, path)
            chosen = select_neighbours(ego, path, neighbours, tracks, cfg)
            tracks = tracks[chosen]
        p = path.as_parameter().tolist()
        self._small_in[:] = [ego.x, ego.y, ego.speed, ego.heading, v_target, *p,
                             *lookahead_gains(ego.speed, cfg)]  # fmt: skip
        w = self._solver.args[5]
        w[:] = 0.0
        self._nb_x[:], self._nb_y[:] = ego.x + _FAR, ego.y + _FAR
        for slot in range(len(chosen)):  # k = 1 .. n_p
            self._nb_x[slot], self._nb_y[slot] = tracks[slot, 1:].real, tracks[slot, 1:].imag
            w[slot] = 1.0
        return chosen

    def _initial_guess(
        self, speed: float, v_target: float, n_used: int
    ) -> tuple[Sequence[float], np.ndarray | None]:
        """Primal and dual starting point (None: zeros): the shifted previous solution when it
        keeps D_safe, else the constant-acceleration profile (:func:`constant_profiles`) that
        keeps D_safe nearest to the one reaching v* (the one violating least when none does).

        The distance constraint keeps the ego outside a disc. Linearised about a guess that
        drives *through* a leader, it points forward, past the leader, and the solver ends in a
        local infeasibility; a guess that stays behind avoids that.
        """
        cfg = self.cfg
        if self._warm_u is not None:
            prev = self._warm_u.tolist()
            warm = [min(max(u, cfg.a_min), cfg.a_max) for u in prev[1:] + prev[-1:]]
            if n_used == 0 or self._margin_of(warm, n_used) >= 0.0:
                return warm, self._warm_lam
        a_goal = target_speed_acceleration(speed, v_target, cfg, cfg.n_p * cfg.dt)
        if n_used == 0:
            return _constant_profile(speed, a_goal, cfg), None
        # the candidate nearest to a_goal that keeps D_safe (a_goal's own, most often), else
        # the one violating least (the first of equals, as np.argmax)
        plan = _constant_profile(speed, a_goal, cfg)
        if self._margin_of(plan, n_used) >= 0.0:
            return plan, None
        accels = [*self._accel_list, a_goal]
        order = sorted(range(len(accels)), key=lambda i: (abs(accels[i] - a_goal), i))
        f, n_c, M = self._cands, cfg.n_c, cfg.max_neighbours
        f.args[4][:] = (speed, a_goal, cfg.v_min, cfg.v_max, cfg.a_min, cfg.a_max)
        f.evaluate()  # all of them at once
        if math.isfinite(f.res[2][0]):  # (see _distance_functions)
            u, d = f.res[0].tolist(), f.res[1].tolist()
            plans = [u[n_c * i : n_c * (i + 1)] for i in range(len(accels))]
            margins = [min(d[M * i : M * i + n_used]) - cfg.d_safe for i in range(len(accels))]
        else:  # one by one
            plans = [_constant_profile(speed, acc, cfg) for acc in accels]
            margins = [self._margin_of(plan, n_used) for plan in plans]
        for i in order:
            if margins[i] >= 0.0:
                return plans[i], None
        nan = [i for i, mg in enumerate(margins) if mg != mg]
        return plans[nan[0] if nan else margins.index(max(margins))], None

    def _margin_of(self, plan: Sequence[float], n_used: int) -> float:
        """:meth:`_margin` of one control sequence (n_c,), by the margin function."""
        f = self._margin1
        f.args[1][:] = plan
        f.evaluate()
        out = f.res[0].tolist()  # [d[M], total]
        if not math.isfinite(out[-1]):  # (see _distance_functions)
            return float(self._margin(self._rollout, np.array([plan], dtype=float), n_used)[0])
        return min(out[:n_used]) - self.cfg.d_safe

    def _margin(self, rollout: _Buffered, plans: np.ndarray, n_used: int) -> np.ndarray:
        """Least distance minus D_safe [m] over k = 2..n_p to the constrained neighbours of each
        control sequence in ``plans`` (m, n_c), by ``rollout`` (mapped over m): shape (m,). In
        numpy; :meth:`_margin_of` computes the same in one CasADi call."""
        cfg = self.cfg
        rollout.args[1][:] = plans.ravel()  # (n_c, m) column-major = (m, n_c) row-major
        rollout()  # (x0, path and gains: shared with the solver)
        X = rollout.res[0].reshape((len(plans), cfg.n_p + 1, 4))[:, 2:, :]  # (m, n_p - 1, 4)
        nb = self._in_nb
        margin = np.full(len(plans), np.inf)
        for j in range(n_used):
            d = np.hypot(X[..., 0] - nb[2 * j, 1:], X[..., 1] - nb[2 * j + 1, 1:])  # (m, n_p - 1)
            margin = np.minimum(margin, d.min(axis=1) - cfg.d_safe)
        return margin

    def _check_by(
        self, c: _Buffered, u: np.ndarray, states: np.ndarray, delta: np.ndarray, n_used: int
    ) -> tuple[float, bool]:
        """:meth:`_check` by the check function ``c``, bound to the buffers of u, states and
        delta (the solver's outputs, or the rollout's input and outputs)."""
        c.evaluate()
        out = c.res[0].tolist()  # [bounds[5], d[M], total]
        if not math.isfinite(out[-1]):  # (see _distance_functions)
            return self._check(u, states, delta, n_used)
        cfg, tol = self.cfg, self.cfg.check_tol
        u_lo, u_hi, v_lo, v_hi, delta_hi = out[:5]
        dmin = min([math.inf, *out[5 : 5 + n_used]])
        ok = (
            u_lo >= cfg.a_min - tol
            and u_hi <= cfg.a_max + tol
            and v_lo >= cfg.v_min - tol
            and v_hi <= cfg.v_max + tol
            and delta_hi <= cfg.delta_max
        )
        return dmin, ok and dmin >= cfg.d_safe - tol

    def _check(
        self, u: np.ndarray, states: np.ndarray, delta: np.ndarray, n_used: int
    ) -> tuple[float, bool]:
        """Check eq. 43 on a plan and its rollout, independently of the solver's status:
        (least distance to a constrained neighbour over k = 1..n_p [m], all bounds hold). In
        numpy; :meth:`_check_by` computes the same in one CasADi call."""
        cfg, tol = self.cfg, self.cfg.check_tol
        v = states[1:, 2]
        ok = bool(
            u.min() >= cfg.a_min - tol
            and u.max() <= cfg.a_max + tol
            and v.min() >= cfg.v_min - tol
            and v.max() <= cfg.v_max + tol
            and np.abs(delta).max() <= cfg.delta_max
        )
        nb = self._in_nb
        dmin = math.inf
        for j in range(n_used):
            d = np.hypot(states[1:, 0] - nb[2 * j], states[1:, 1] - nb[2 * j + 1])
            dmin = min(dmin, float(d.min()))
        return dmin, ok and dmin >= cfg.d_safe - tol

    def _fallback(
        self,
        ego: VehicleState,
        v_target: float,
        ids: tuple[str, ...],
        n_used: int,
        t0: float,
        status: str,
        iters: int,
        solver_ms: float = 0.0,
    ) -> MpcResult:
        """Alg. 3's else branch: the PID on speed drives this step; counted. No faster than
        the IDM (eq. 26, the inspector's following parameters) behind the nearest constrained
        neighbour ahead on the path: the PID tracks v* and knows no leader, and it drove an
        ego whose problem had turned infeasible behind a braking HDV into it at full
        acceleration (a speed and a gap controller, the more cautious one acting, as in ACC)."""
        cfg = self.cfg
        u = min(self.pid(ego.speed, v_target), self._gap_limit(ego))
        plan = np.full(cfg.n_c, u)
        self._rollout.args[1][:] = plan
        self._rollout.evaluate()  # (x0, path and gains: shared with the solver)
        states = self._rollout.res[0].reshape((4, cfg.n_p + 1), order="F").T.copy()
        delta = self._rollout.res[1].copy()
        dmin, _ = self._check_by(self._checker_pid, plan, states, delta, n_used)
        self._warm_u = None  # a failed solve is no starting point
        self._warm_lam = None
        self.n_solves += 1
        self.n_fallbacks += 1
        return MpcResult(
            u=u,
            fallback=True,
            status=status,
            solve_ms=(time.perf_counter() - t0) * 1e3,
            solver_ms=solver_ms,
            u_plan=plan,
            states=states,
            delta=delta,
            min_distance=dmin,
            neighbours=ids,
            iterations=iters,
        )

    def _gap_limit(self, ego: VehicleState) -> float:
        """IDM's acceleration [m/s^2] behind the nearest of the last solve's constrained
        neighbours that is ahead of the ego in its lane (overlapping it sideways) and drives
        along its path (within 60 deg of its direction), bumper to bumper (a position is a
        front); a_max when none is."""
        path, nbs = self._constrained
        _, ego_lat = path.frenet(np.array([ego.x, ego.y]), (ego.x, ego.y))
        ahead = []
        for nv in nbs:
            s, lat = path.frenet(np.array([nv.x, nv.y]), (ego.x, ego.y))
            if path.kind is PathKind.RING:  # the path's direction where the neighbour is
                along = math.atan2(nv.y, nv.x) + 0.5 * math.pi
            else:
                along = path.heading
            # a leader: ahead, in the ego's lane (the two overlap sideways) and driving along
            # the path. One beside or crossing it is none (braking for an HDV passing on the
            # outer lane stopped an ego crossing that lane to its exit in the HDVs' path).
            if (
                float(s) > 0.0
                and abs(float(lat - ego_lat)) < 0.5 * (ego.width + nv.width)
                and math.cos(nv.heading - along) > 0.5
            ):
                ahead.append((float(s) - nv.length, nv.speed))
        if not ahead:
            return self.cfg.a_max
        gap, v_lead = min(ahead)
        idm = self.prediction.idm
        # (desired speed v_max: the gap's term alone, the PID tracks v*)
        a = idm_acceleration(max(ego.speed, 0.0), self.cfg.v_max, max(gap, 0.1), v_lead, idm)
        return min(self.cfg.a_max, max(self.cfg.a_min, a))


def _as_held(r: MpcResult) -> MpcResult:
    """``r`` returned again by :meth:`MpcController.control` without a new solve."""
    return MpcResult(
        u=r.u,
        fallback=r.fallback,
        status=r.status,
        solve_ms=0.0,
        solver_ms=0.0,
        u_plan=r.u_plan,
        states=r.states,
        delta=r.delta,
        min_distance=r.min_distance,
        neighbours=r.neighbours,
        iterations=r.iterations,
        held=True,
    )
