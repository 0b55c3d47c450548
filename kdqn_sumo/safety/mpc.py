"""MPC speed control (paper Sec. V, eqs. 42-44, Alg. 3) with a PID fallback; pure, no SUMO.

The high-level action gives a target speed v*; this module turns it into the ego's longitudinal
acceleration u[0]. One CasADi ``Opti`` problem is built once per controller and turned into a
function (``opti.to_function``); every call only changes its parameters (ego state, v*, the path,
the predicted neighbour positions) and its initial guess (the previous solution, shifted).

Problem (eq. 44, Alg. 3), k = 0 .. N_p - 1, decision variables u(0 .. N_c - 1), u(k) = u(N_c - 1)
after (:func:`~kdqn_sumo.safety.mpc_casadi.build_solver`):

* model, eq. 42 (kinematic bicycle, forward Euler, sampling time dt, wheelbase L)::

      p(k+1) = p(k) + v(k) [cos h(k), sin h(k)] dt
      v(k+1) = v(k) + u(k) dt          (rounded at 0: a braking car stops)
      h(k+1) = h(k) + v(k) tan(delta(k)) dt / L

  with delta(k) from Alg. 3's ``compute_steering`` (in ``mpc_casadi.rollout_function``):
  curvature feed-forward atan(L kappa) plus a linearised pure-pursuit correction on the lateral and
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
shifted previous solution (primal and dual), on preallocated arrays (``Function.buffer``). Two
backends run this one algorithm (``MpcConfig.backend``, built by
:func:`~kdqn_sumo.safety.mpc_casadi.functions`):

* ``"codegen"`` (the default): the whole solve generated as C in one library, the SQP loop with
  DAQP (the casadi wheel ships its C library), the rollout, margins and checks, and the
  neighbours' prediction and selection (``mpc_casadi.neighbour_function``; their paths,
  ``prediction.path_of``, stay in Python); compiled once by gcc -O2 and cached by a hash of the
  source (``$KDQN_SUMO_CACHE``). Its status is sqpmethod's own convergence test on the KKT
  residuals it returns ("Solve_Succeeded" or "Not_Converged"); it reports no iteration count.
* ``"casadi"``, the reference: sqpmethod in CasADi's runtime, its NLP functions compiled by
  CasADi's JIT where a C compiler is found (``mpc_casadi._jit_options``), the neighbours in numpy
  (:meth:`MpcController.predict`, :func:`select_neighbours`); it is what runs when the library
  cannot be built (no C compiler, or ``KDQN_MPC_JIT=0``).

The two give the same plans and rollouts bit for bit on the 300 recorded and 2,000 synthetic
scenes (``tests/test_mpc.py`` asserts 1e-9 on the recorded ones and equal inputs on 600) and
the same ``scripts/fixed_seed.py`` hashes. One caveat: the compiled frenet angle is libm's atan2,
which differs from numpy's in the last bit on some inputs, so a neighbour exactly at a
relevance threshold (within about 1e-14 m) could be chosen differently; none was.

Measured with ``kdqn-sumo bench mpc`` (the 300 recorded scenes, 3 repeats) on this 2-core
machine, shared with other engineers' runs: eleven runs at a load average of 1.2-1.5, the whole
``solve()`` call median 0.117-0.180 ms, p99 0.38-0.96 ms (the solver alone 0.039-0.058 /
0.20-0.31 ms); five runs of the code before this backend (b6cf71b) interleaved with them:
0.41-0.57 ms and 0.87-1.24 ms. Under a load average of about 4 the medians were 0.14-0.18 ms and
some p99 4-5 ms (a 4 ms time slice lost to another process). The first build of the library
takes 20-40 s here; a process that finds it cached loads it in under a second. Deterministic
counts (callgrind, the same scenes): 0.97 M instructions a solve against 2.51 M before; of them
the generated solver 34 % (its Hessian the largest part), the compiled neighbour function 11 %,
the neighbours' paths in Python (``prediction.path_of``) 23 %, the rest Python glue. Success
97.3 % (292 of 300): the 8 failures are infeasible scenes, 3 already closer than D_safe at k = 1
and 5 that IPOPT reports infeasible too. Earlier (December, synthetic scenes, the runtime
backend before its JIT): IPOPT with its warm-start options on the same problem took a median of
1.9 ms, p99 6.9 ms, success 97 %, agreeing on all but 3 of 2000 scenes; qpOASES is as good as
DAQP but prints a licence banner that cannot be switched off; qrqp has 50-400 ms outliers; OSQP
is inexact (more SQP iterations, 93 %).

The function from ``to_function`` never raises on failure: the solver status is read on every
solve *and* the rollout of the returned plan is checked against eq. 43; a failure, an
infeasible problem or a failed check hands the step to :class:`PidSpeedController` (Alg. 3's
``PID_controller``, on v* as in the paper) and is counted (``MpcController.n_fallbacks``; the env
puts it in ``info["mpc_fallback"]``).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from itertools import chain

import numpy as np

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.mpc_casadi import (
    N_PATH,
    N_VEH,
    ROAD_CODE,
    SLOTS,
    Buffered,
    functions,
)
from kdqn_sumo.safety.mpc_problem import (
    FAR,
    N_CANDIDATES,
    MpcConfig,
    PathKind,
    PathSpec,
    SolverName,
    constant_profile,
    constant_profiles,
    lookahead_gains,
    prediction_times,
    select_neighbours,
)
from kdqn_sumo.safety.prediction import Forecast, path_of, port_geometry, positions
from kdqn_sumo.safety.speed_control import PidSpeedController, target_speed_acceleration
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.idm import idm_acceleration
from kdqn_sumo.world.records import Road, VehicleState

_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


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
    iterations: int  # solver iterations (0 when not solved, or by the generated solver)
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
        fs = functions(cfg)
        self._generated = fs.generated
        self._solver = Buffered(fs.solver)
        # the neighbours' prediction and selection, compiled, with the generated solver (the
        # "casadi" backend, the reference, keeps the numpy ones: predict, select_neighbours)
        self._nbk: Buffered | None = None
        if fs.neighbours is not None:
            self._nbk = f = Buffered(fs.neighbours[-1])
            # the smaller ones on the leading parts of its buffers (column-major: slots last)
            self._nbk_by_n: list[Buffered] = []
            for fn in fs.neighbours:
                g = f if fn.nnz_in(0) == f.args[0].size else Buffered(fn)
                if g is not f:
                    for i in range(4):
                        g.share_arg(i, f.args[i][: fn.nnz_in(i)])
                    for i in range(5):
                        g.share_res(i, f.res[i][: fn.nnz_out(i)])
                self._nbk_by_n += [g] * (fn.nnz_in(0) // N_PATH - len(self._nbk_by_n) + 1)
            f.args[2][:] = prediction_times(cfg.dt, n_p)
            f.args[3][11:18] = (cfg.corridor_margin, cfg.v_max, cfg.a_max, -cfg.a_min, cfg.d_safe,
                                cfg.time_gap * cfg.v_max, 0.0)  # fmt: skip
            f.args[3][24:] = (float(cfg.neighbour_model == "constant_accel"),
                              float(self.prediction.position_reference == "front"))  # fmt: skip
            self._packers = [  # n vehicles' rows and own numbers into the input buffers
                (struct.Struct(f"{n * N_PATH}d"), struct.Struct(f"{n * N_VEH}d"))
                for n in range(SLOTS + 1)
            ]
            self._nbk_x = f.res[0].reshape((SLOTS, n_p + 1))
            self._nbk_y = f.res[1].reshape((SLOTS, n_p + 1))
            pc = self.prediction
            self._ports = port_geometry(
                self.geometry, pc.port_end_distance, pc.entry_join_deg, pc.exit_split_deg
            )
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
        self._rollout = Buffered(fs.rollout)  # the fallback's prediction
        self._margin1 = Buffered(fs.margin)  # an initial guess's D_safe
        self._cands = Buffered(fs.candidates)  # and all candidates'
        self._checker = Buffered(fs.check)  # eq. 43 on the solution
        self._checker_pid = Buffered(fs.check)  # and on the fallback's plan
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
        self._accel_list = np.linspace(cfg.a_max, cfg.a_min, N_CANDIDATES - 1).tolist()
        self.pid = PidSpeedController.from_config(cfg)
        self.n_solves = 0
        self.n_fallbacks = 0
        self._warm_u: np.ndarray | None = None
        self._warm_lam: np.ndarray | None = None
        self._held: MpcResult | None = None
        self._held_target: float | None = None
        self._steps_since_solve = 0
        self._constrained: tuple[PathSpec | None, list[VehicleState]] = (None, [])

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
        forecast: Forecast | None = None,
    ) -> MpcResult:
        """Call once per SUMO step: re-solves every ``hold_steps`` steps (or at once when v*
        changes or nothing is held) and otherwise returns the held result (``held=True``).
        ``forecast``: the layer's prediction of this instant (its paths are read; see
        :meth:`solve`)."""
        if (
            self._held is not None
            and self._steps_since_solve < self.cfg.hold_steps
            and self._held_target == v_target
        ):
            self._steps_since_solve += 1
            return _as_held(self._held)
        result = self.solve(ego, v_target, neighbours, path, forecast)
        self._held, self._held_target, self._steps_since_solve = result, v_target, 1
        return result

    def solve(
        self,
        ego: VehicleState,
        v_target: float,
        neighbours: Sequence[VehicleState],
        path: PathSpec,
        forecast: Forecast | None = None,
    ) -> MpcResult:
        """Solve the MPC once for the current state (Alg. 3); the PID takes over on failure.

        Warm start: the previous solution shifted by one MPC period (primal and dual), when it
        still keeps D_safe (see :meth:`_initial_guess`). ``forecast``: the layer's prediction of
        the same instant (:class:`~kdqn_sumo.safety.prediction.Forecast`), whose neighbour paths
        are then read instead of made again (used only if it has this controller's geometry and
        prediction configuration).
        """
        t0 = time.perf_counter()
        cfg = self.cfg
        chosen = self._set_inputs(ego, v_target, neighbours, path, forecast)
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
        r = self._solver.res
        if self._generated:  # sqpmethod's convergence test, on the KKT residuals it returns
            iters = 0  # (the generated solver does not report it)
            ok = r[4][0] < cfg.tol and r[5][0] < cfg.tol
            status = "Solve_Succeeded" if ok else "Not_Converged"
        else:
            stats = self._solver.stats()
            status = str(stats.get("return_status", "unknown"))
            iters = int(stats.get("iter_count", 0))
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
        t = prediction_times(cfg.dt, cfg.n_p)
        return positions(neighbours, self.geometry, self.prediction, t, v0, a, v_end)

    def _set_inputs(
        self,
        ego: VehicleState,
        v_target: float,
        neighbours: Sequence[VehicleState],
        path: PathSpec,
        forecast: Forecast | None = None,
    ) -> list[int]:
        """Set the solver's inputs but the initial guess: x0, v*, path, gains and, for the
        neighbours :func:`select_neighbours` chooses (returned), nb and w (an empty slot is
        far away, weight 0)."""
        cfg = self.cfg
        if self._nbk is not None:  # compiled: the same numbers as below
            return self._set_inputs_compiled(ego, v_target, neighbours, path, forecast)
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
        self._nb_x[:], self._nb_y[:] = ego.x + FAR, ego.y + FAR
        for slot in range(len(chosen)):  # k = 1 .. n_p
            self._nb_x[slot], self._nb_y[slot] = tracks[slot, 1:].real, tracks[slot, 1:].imag
            w[slot] = 1.0
        return chosen

    def _set_inputs_compiled(
        self,
        ego: VehicleState,
        v_target: float,
        neighbours: Sequence[VehicleState],
        path: PathSpec,
        forecast: Forecast | None = None,
    ) -> list[int]:
        """:meth:`_set_inputs` with :meth:`predict` and :func:`select_neighbours` in one
        compiled call per ``SLOTS`` neighbours (the paths, :func:`path_of`, in Python:
        :func:`~kdqn_sumo.safety.mpc_casadi.neighbour_function`)."""
        cfg, f = self.cfg, self._nbk
        assert f is not None
        is_ring = path.kind is PathKind.RING
        p = path.as_parameter().tolist()
        self._small_in[:] = [ego.x, ego.y, ego.speed, ego.heading, v_target, *p,
                             *lookahead_gains(ego.speed, cfg)]  # fmt: skip
        w = self._solver.args[5]
        w[:] = 0.0
        self._nb_x[:], self._nb_y[:] = ego.x + FAR, ego.y + FAR
        if not neighbours:
            return []
        e = f.args[3]
        e[:3] = (ego.x, ego.y, ego.speed)
        e[3:9] = (1.0, path.radius, 0.0, 0.0, 0.0, 0.0) if is_ring else (
            0.0, 1.0, path.x0, path.y0, math.cos(path.heading), math.sin(path.heading))  # fmt: skip
        e[9:11] = (math.atan2(ego.y, ego.x), ego.width)
        leaves = is_ring and math.isfinite(path.leave_s)
        e[18:24] = (
            float(ego.road is Road.APPROACH), math.cos(ego.heading), math.sin(ego.heading),
            -1.0 if ego.arm is None else ego.arm, float(leaves), path.leave_s if leaves else 0.0,
        )  # fmt: skip
        # (predict: a neighbour leaving by the ego's outlet is predicted on round the ring)
        same_exit = ego.exit_arm if is_ring else None
        geo, pc, ports, road = self.geometry, self.prediction, self._ports, ROAD_CODE
        if forecast is not None and not (
            (forecast.cfg is pc or forecast.cfg == pc)
            and (forecast.geometry is geo or forecast.geometry == geo)
        ):  # (the layer's own: the same objects, no field-by-field comparison per solve)
            forecast = None  # (another model's paths)
        found: list[tuple[float, int]] = []  # (distance now, index) of those that matter
        tracks: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # (copied when several calls)
        several = len(neighbours) > SLOTS
        rows_in, veh_in, res = f.args[0], f.args[1], f.res
        for start in range(0, len(neighbours), SLOTS):
            chunk = neighbours[start : start + SLOTS]
            rows, veh = [], []
            for nv in chunk:
                arm = nv.exit_arm
                if same_exit is not None and arm == same_exit:
                    arm = None
                rows.append(
                    path_of(nv, geo, pc, ports=ports, exit_arm=arm)
                    if forecast is None
                    else forecast.path(nv, 0, arm)
                )
                veh += (nv.speed, nv.accel, nv.length, nv.width, nv.x, nv.y, road[nv.road],
                        -1.0 if nv.arm is None else nv.arm)  # fmt: skip
            n = len(chunk)
            pack_rows, pack_veh = self._packers[n]  # (exact doubles, the fastest way in)
            pack_rows.pack_into(rows_in, 0, *chain.from_iterable(rows))
            pack_veh.pack_into(veh_in, 0, *veh)
            self._nbk_by_n[n].evaluate()  # (the smallest that holds n: outputs in f's)
            rel, dist = res[2].tolist(), res[3].tolist()
            for j in range(n):
                if rel[j]:
                    found.append((dist[j], start + j))
                    if several:
                        tracks[start + j] = (self._nbk_x[j, 1:].copy(), self._nbk_y[j, 1:].copy())
        found.sort()  # nearest first, then by index (as a stable argsort)
        chosen = [i for _, i in found[: cfg.max_neighbours]]
        for slot, i in enumerate(chosen):  # k = 1 .. n_p
            if several:
                self._nb_x[slot], self._nb_y[slot] = tracks[i]
            else:
                self._nb_x[slot], self._nb_y[slot] = self._nbk_x[i, 1:], self._nbk_y[i, 1:]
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
            return constant_profile(speed, a_goal, cfg), None
        # the candidate nearest to a_goal that keeps D_safe (a_goal's own, most often), else
        # the one violating least (the first of equals, as np.argmax)
        plan = constant_profile(speed, a_goal, cfg)
        if self._margin_of(plan, n_used) >= 0.0:
            return plan, None
        accels = [*self._accel_list, a_goal]
        order = sorted(range(len(accels)), key=lambda i: (abs(accels[i] - a_goal), i))
        f, n_c, M = self._cands, cfg.n_c, cfg.max_neighbours
        f.args[4][:] = (speed, a_goal, cfg.v_min, cfg.v_max, cfg.a_min, cfg.a_max)
        f.evaluate()  # all of them at once
        if math.isfinite(f.res[2][0]):  # (see distance_functions)
            u, d = f.res[0].tolist(), f.res[1].tolist()
            plans = [u[n_c * i : n_c * (i + 1)] for i in range(len(accels))]
            margins = [min(d[M * i : M * i + n_used]) - cfg.d_safe for i in range(len(accels))]
        else:  # one by one
            plans = [constant_profile(speed, acc, cfg) for acc in accels]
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
        if not math.isfinite(out[-1]):  # (see distance_functions)
            return float(self._margin(self._rollout, np.array([plan], dtype=float), n_used)[0])
        return min(out[:n_used]) - self.cfg.d_safe

    def _margin(self, rollout: Buffered, plans: np.ndarray, n_used: int) -> np.ndarray:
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
        self, c: Buffered, u: np.ndarray, states: np.ndarray, delta: np.ndarray, n_used: int
    ) -> tuple[float, bool]:
        """:meth:`_check` by the check function ``c``, bound to the buffers of u, states and
        delta (the solver's outputs, or the rollout's input and outputs)."""
        c.evaluate()
        out = c.res[0].tolist()  # [bounds[5], d[M], total]
        if not math.isfinite(out[-1]):  # (see distance_functions)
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


__all__ = [
    "MpcConfig",
    "MpcController",
    "MpcResult",
    "PathKind",
    "PathSpec",
    "SolverName",
    "constant_profiles",
    "lookahead_gains",
    "select_neighbours",
]
