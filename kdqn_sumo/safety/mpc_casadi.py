"""The MPC's model (eq. 42) and problem (eqs. 43-44, J_c) in CasADi, and its solver.

:func:`rollout_function` is eq. 42 with Alg. 3's steering; :func:`build_solver` the condensed
problem solved by ``sqpmethod`` (see :mod:`kdqn_sumo.safety.mpc`'s docstring, "Solver");
:func:`distance_functions` and :func:`candidates_function` the reductions the controller runs
around it; :class:`Buffered` evaluates any of them in place on numpy arrays.
"""

from __future__ import annotations

import hashlib
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from kdqn_sumo.safety.jit_cc import cache_dir
from kdqn_sumo.safety.mpc_problem import FAR, N_CANDIDATES, MpcConfig

_V_EPS = 0.1  # [m/s] smoothing of the stop at v = 0 (see _stop_at_zero)
_SQRT_EPS = 1e-6  # [m^2] inside the distance square root, keeps its derivative finite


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


def rollout_function(cfg: MpcConfig) -> ca.Function:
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
        xr = x + (1 - is_ring) * FAR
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


def distance_functions(rollout: ca.Function, cfg: MpcConfig) -> tuple[ca.Function, ca.Function]:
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


def candidates_function(rollout: ca.Function, cfg: MpcConfig) -> ca.Function:
    """``candidates(x0, path, gains, nb, e) -> (U[n_c, m], d[M, m], total)``, e = (speed,
    a_goal, v_min, v_max, a_min, a_max): the m = N_CANDIDATES initial guesses of
    :meth:`MpcController._initial_guess` as :func:`constant_profiles` computes them (the same
    operations; the bounds are inputs, as the config's of the moment, and so that CasADi does
    not turn 0 - v into -v), and their margins as ``margin`` of :func:`distance_functions`
    (``total``: see there)."""
    M, n_p, n_c = cfg.max_neighbours, cfg.n_p, cfg.n_c
    x0, path, gains = ca.SX.sym("x0", 4), ca.SX.sym("path", 5), ca.SX.sym("gains", 2)
    nb = ca.SX.sym("nb", 2 * M, n_p)
    e = ca.SX.sym("e", 6)
    speed, a_goal, v_min, v_max, a_min, a_max = ca.vertsplit(e)
    accels = [*np.linspace(cfg.a_max, cfg.a_min, N_CANDIDATES - 1).tolist(), a_goal]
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


# The "casadi" backend: the solver's functions (the NLP's and its derivatives', evaluated at
# every SQP iteration) are compiled to C by CasADi's JIT (gcc -O1) when a C compiler is found;
# the object file is cached (jit_cc.py: the first build compiles for 5-10 s here, later ones
# load it in ~0.5 s) and each configuration is built once per process (functions). The compiled
# code does the same floating-point operations in the same order as CasADi's virtual machine:
# the solutions are the same bit for bit (checked on 1,800 recorded and synthetic solves and on
# the fixed-seed runs); the solver is about 2.5x faster. KDQN_MPC_JIT=0 switches it off (and
# the "codegen" backend with it).


def _jit_options(directory: str) -> dict[str, Any] | None:
    """CasADi's JIT options for the solver, its files in ``directory`` (removed by the caller
    once the library is loaded), or None (switched off, or no C compiler)."""
    if os.environ.get("KDQN_MPC_JIT", "1") == "0":
        return None
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    wrapper = Path(__file__).with_name("jit_cc.py")  # the compiler with a cache of its objects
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
        # the parameters' multipliers are not used: not computed (a reverse sweep per solve)
        "calc_lam_p": False,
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


class Buffered:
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


def build_solver(cfg: MpcConfig, rollout: ca.Function, generate: bool = False) -> ca.Function:
    """The Opti problem of Alg. 3 as ``mpc(x0, v*, path, gains, nb, w, u0, lam0) ->
    (u, lam_g, X, delta, pr_inf, du_inf)``: nb (2M, n_p) [m] neighbour positions at k = 1..n_p
    (rows 2i, 2i+1 for slot i), w (M,) 1 for a used slot and 0 for an empty one, u0 and lam0
    the initial guess; X (4, n_p + 1) and delta (1, n_p) the rollout of the solution;
    pr_inf and du_inf its KKT residuals as ``sqpmethod`` tests them (greatest constraint
    violation, inf-norm of the Lagrangian's gradient).

    ``generate``: the function to generate as C (the SQP loop and DAQP included, see
    :func:`functions`), else CasADi's runtime with its NLP functions compiled by CasADi's JIT
    where it can.
    """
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
    if cfg.v_min > 0.0:  # v >= 0 holds by the model (see rollout_function)
        opti.subject_to(vs >= cfg.v_min)
    opti.minimize(J)
    # the KKT residuals of sqpmethod's convergence test (all constraints are in g: no lam_x)
    g, lam = opti.g, opti.lam_g
    pr_inf = ca.mmax(ca.vertcat(0.0, opti.lbg - g, g - opti.ubg))
    du_inf = ca.norm_inf(ca.gradient(opti.f + ca.dot(lam, g), u))  # (one reverse sweep)
    name, opts = _solver_options(cfg)
    args = (
        "mpc",
        [x0, v_ref, path, gains, nb, w, u, opti.lam_g],
        [u, opti.lam_g, X, delta, pr_inf, du_inf],
    )
    if generate:
        opti.solver(name, opts)
        return opti.to_function(*args)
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


_CODEGEN_FLAGS = ("-O2", "-fPIC", "-shared")  # (no -ffast-math: IEEE arithmetic, as CasADi's)


def _generated(name: str, fs: Sequence[ca.Function]) -> list[ca.Function] | None:
    """The functions ``fs`` generated as C in one file (``CodeGenerator``: sqpmethod and DAQP
    are C in CasADi), compiled against the DAQP that the casadi wheel ships, and loaded
    (``ca.external``, by their names); the shared library is cached by a hash of the source,
    the flags and the compiler, like :mod:`kdqn_sumo.safety.jit_cc` (the first build compiles
    for about 10 s here). None when ``KDQN_MPC_JIT=0``, without a C compiler or DAQP's files, or
    when the build fails."""
    cc = shutil.which("gcc") or shutil.which("cc")
    root = Path(ca.__file__).parent
    include, daqp = root / "include", root / "libdaqpstat.a"
    if (
        os.environ.get("KDQN_MPC_JIT", "1") == "0"
        or cc is None
        or not (include / "daqp").is_dir()
        or not daqp.is_file()
    ):
        return None
    with tempfile.TemporaryDirectory(prefix="kdqn_mpc_gen_") as tmp:
        try:
            gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            for f in fs:
                gen.add(f)
            gen.generate(tmp + os.sep)  # (into the folder: no change of working directory)
        except (OSError, RuntimeError):
            return None
        src = Path(tmp) / f"{name}.c"
        key = hashlib.sha256(src.read_bytes())
        st = os.stat(cc)
        key.update(repr((cc, st.st_size, st.st_mtime_ns, _CODEGEN_FLAGS, ca.__version__)).encode())
        lib = Path(cache_dir()) / f"{name}_{key.hexdigest()[:32]}.so"
        if not lib.is_file():
            out = Path(tmp) / f"{name}.so"
            cmd = [cc, *_CODEGEN_FLAGS, str(src), "-o", str(out), f"-I{include}", str(daqp), "-lm"]
            if subprocess.run(cmd, capture_output=True).returncode != 0:
                return None
            try:  # stored atomically (parallel runs may build the same source)
                lib.parent.mkdir(parents=True, exist_ok=True)
                fd, part = tempfile.mkstemp(dir=lib.parent, suffix=".tmp")
                os.close(fd)
                shutil.copyfile(out, part)
                os.replace(part, lib)
            except OSError:  # no cache (read-only home): loaded from the temporary folder
                lib = out
        try:
            return [ca.external(f.name(), str(lib)) for f in fs]  # (loaded: outlive the file)
        except RuntimeError:
            return None


@dataclass(frozen=True, slots=True, eq=False)
class Functions:
    """The CasADi functions of one configuration (see :func:`functions`)."""

    solver: ca.Function  # build_solver
    rollout: ca.Function  # rollout_function
    margin: ca.Function  # distance_functions
    check: ca.Function
    candidates: ca.Function  # candidates_function
    neighbours: tuple[ca.Function, ...] | None  # neighbour_function of SLOT_SIZES (generated)
    generated: bool  # all of them generated as C and compiled (the "codegen" backend)


_FUNCTIONS: dict[tuple[MpcConfig, bool], Functions] = {}  # by (configuration, JIT on)


def functions(cfg: MpcConfig) -> Functions:
    """The controller's functions for ``cfg``, built once per configuration and process. The
    ``codegen`` backend (with ``sqp_daqp``) generates them all as C in one library; where that
    cannot be built, and for the ``casadi`` backend, the solver runs in CasADi's runtime (its
    NLP functions compiled by CasADi's JIT where it can) and the others in its virtual
    machine."""
    key = (cfg, os.environ.get("KDQN_MPC_JIT", "1") != "0")
    found = _FUNCTIONS.get(key)
    if found is not None:
        return found
    rollout = rollout_function(cfg)
    margin, check = distance_functions(rollout, cfg)
    candidates = candidates_function(rollout, cfg)
    fs = None
    if cfg.backend == "codegen" and cfg.solver == "sqp_daqp":
        solver = build_solver(cfg, rollout, generate=True)
        fs = _generated(
            "mpc",
            [solver, rollout, margin, check, candidates]
            + [neighbour_function(cfg, s) for s in SLOT_SIZES],
        )
    if fs is not None:
        found = Functions(*fs[:5], neighbours=tuple(fs[5:]), generated=True)
    else:
        solver = build_solver(cfg, rollout)
        found = Functions(solver, rollout, margin, check, candidates, None, generated=False)
    _FUNCTIONS[key] = found
    return found


# The neighbours' prediction and relevance (MpcController.predict, select_neighbours) in one
# compiled call: the same operations as prediction.evaluate_paths / speed_profile and
# mpc_problem.select_neighbours, in the same order, on SLOTS vehicles at once.
SLOTS = 16  # [-] vehicles per call of the neighbour function (more: several calls)
SLOT_SIZES = (4, 8, 12, SLOTS)  # [-] its sizes: the smallest that holds them is called
N_PATH = 23  # [-] path parameters of a vehicle (prediction._PATH_FIELDS)
N_VEH = 8  # [-] a vehicle's own numbers (see neighbour_function)
EGO_INPUTS = 26  # [-] the ego's and the config's numbers (see neighbour_function)
ROAD_CODE = {"ring": 0.0, "approach": 1.0, "outlet": 2.0}  # Road's values as numbers


def neighbour_function(cfg: MpcConfig, slots: int = SLOTS) -> ca.Function:
    """``neighbours(rows[23, S], veh[8, S], t[K], e[26]) -> (X[K, S], Y[K, S], rel[S],
    dist[S], s0[S])``, S = ``SLOTS``, K = n_p + 1.

    rows: each vehicle's path (prediction.path_of); veh: its speed [m/s], acceleration
    [m/s^2], length and width [m], x and y [m], road (``ROAD_CODE``) and arm (-1: none); t (K,)
    [s] the instants; e: ego x, y [m], speed [m/s], then the path (is_ring, radius, x0, y0, cos
    and sin of its heading), atan2 of the ego's position, the ego's width [m], the corridor
    margin [m], v_max, a_max, -a_min, D_safe, time_gap v_max, a zero (so that CasADi folds no
    0 - x into -x), then 1 when the ego is on an approach, the cos and sin of its heading, its
    arm (-1: none), 1 when its path leaves the ring (then leave_s [m]), 1 for the
    constant-acceleration neighbour model, 1 when positions are fronts. Outputs: the predicted
    positions x + i y at t (as ``MpcController.predict``), whether each vehicle matters
    (:func:`~kdqn_sumo.safety.mpc_problem.select_neighbours`'s rules), its distance to the ego
    now [m], and its path coordinate s [m] now.
    """
    S, K = slots, cfg.n_p + 1
    t, e = ca.SX.sym("t", K), ca.SX.sym("e", EGO_INPUTS)
    ex, ey, speed, is_ring, radius, x0, y0, c, sn, th_o = (e[i] for i in range(10))
    ego_w, margin, v_max, a_max, b_max, d_safe, gap_add, zero = (e[i] for i in range(10, 18))
    on_approach, ux, uy, ego_arm, leaves, leave_s, accel_model, fronts = (
        e[i] for i in range(18, 26)
    )
    half_pi, two_pi = 0.5 * math.pi, 2 * math.pi

    def profile(v0: ca.SX, vt: ca.SX, up_rate: ca.SX, down_rate: ca.SX, tk: ca.SX) -> ca.SX:
        """prediction.speed_profile's distance at one instant."""
        up = vt >= v0
        rate = ca.if_else(up, up_rate, down_rate)
        a = ca.if_else(up, rate, -rate)
        tt = ca.fmin(tk, ca.fabs(vt - v0) / rate)
        return v0 * tt + 0.5 * a * tt * tt + vt * (tk - tt)

    def frenet(x: ca.SX, y: ca.SX) -> tuple[ca.SX, ca.SX]:
        """PathSpec.frenet relative to the ego, ring and line alike (selected by is_ring)."""
        d = ca.fmod(ca.atan2(y, x) - th_o + half_pi, two_pi)
        d = ca.if_else(d < zero, d + two_pi, d)  # (np.mod: the divisor's sign)
        s_ring, lat_ring = (d - half_pi) * radius, radius - ca.hypot(x, y)
        s_line = (x - ex) * c + (y - ey) * sn
        lat_line = -(x - x0) * sn + (y - y0) * c
        return ca.if_else(is_ring, s_ring, s_line), ca.if_else(is_ring, lat_ring, lat_line)

    _, ego_lat = frenet(ex, ey)
    lo, hi = ca.fmin(zero, ego_lat), ca.fmax(zero, ego_lat)
    v0e = ca.fmin(ca.fmax(speed, zero), v_max)
    s_min = [profile(v0e, zero, a_max, b_max, t[k]) for k in range(K)]
    reach = [profile(v0e, v_max, a_max, b_max, t[k]) + d_safe + gap_add for k in range(K)]
    row, v = ca.SX.sym("row", N_PATH), ca.SX.sym("v", N_VEH)
    (ax, ay, aux, auy, a_len, _, th0, r0, r1, s_tr, lt, b_len, _,
     cx, cy, cux, cuy, c_len, dx, dy, dux, duy, _) = (row[i] for i in range(N_PATH))  # fmt: skip
    speed_nv, acc_nv, length, width, x_nv, y_nv, road, arm = (v[i] for i in range(N_VEH))
    # MpcController.predict: speed within [0, v_max], to a stop or to v_max at its acceleration
    v0 = ca.fmin(ca.fmax(speed_nv, zero), v_max)
    acc = ca.if_else(accel_model, acc_nv, zero)
    v_end = ca.if_else(acc < zero, zero, ca.if_else(acc > zero, v_max, v0))
    half_len = ca.if_else(fronts, 0.5 * length, zero)
    rate = ca.fmax(ca.fabs(acc), 1e-6)
    half = 0.5 * (ego_w + width) + margin
    dr = r1 - r0
    col_x, col_y, any_in, out, s_now, dist = [], [], zero, zero, zero, zero
    for k in range(K):
        s = profile(v0, v_end, rate, rate, t[k]) + half_len
        in_a = s < a_len  # prediction.evaluate_paths, positions only
        rem = s - a_len
        in_b = ca.logic_and(rem < b_len, ca.logic_not(in_a))
        sb = ca.fmin(ca.fmax(rem, zero), b_len)
        in_tr = sb < s_tr
        frac = ca.fmin(sb / s_tr, 1.0)
        th = th0 + ca.if_else(
            in_tr, lt * frac / (r0 + 0.5 * dr * frac), lt / (0.5 * (r0 + r1)) + (sb - s_tr) / r1
        )
        rad = r0 + dr * frac
        rem2 = rem - b_len
        in_c = ca.logic_and(rem2 < c_len, ca.logic_and(ca.logic_not(in_a), ca.logic_not(in_b)))
        m_a = ca.fmin(s, a_len)
        m_c = ca.fmin(ca.fmax(rem2, zero), c_len)
        m_d = ca.fmax(rem2 - c_len, zero)
        x = ca.if_else(in_a, ax + aux * m_a, ca.if_else(
            in_b, rad * ca.cos(th), ca.if_else(in_c, cx + cux * m_c, dx + dux * m_d)))  # fmt: skip
        y = ca.if_else(in_a, ay + auy * m_a, ca.if_else(
            in_b, rad * ca.sin(th), ca.if_else(in_c, cy + cuy * m_c, dy + duy * m_d)))  # fmt: skip
        sk, latk = frenet(x, y)
        in_corr = ca.logic_and(latk >= lo - half, latk <= hi + half)
        if k == 0:
            out = ca.logic_and(in_corr, sk <= zero)
            s_now, dist = sk, ca.hypot(x - ex, y - ey)
        else:
            ahead = ca.logic_and(sk > s_min[k], sk <= reach[k])
            any_in = ca.logic_or(any_in, ca.logic_and(in_corr, ahead))
        col_x.append(x)
        col_y.append(y)
    # behind the ego on its approach (in either lane), or on the ring past the ego's exit now
    behind = ca.logic_and(
        ca.logic_and(on_approach, road == ROAD_CODE["approach"]),
        ca.logic_and(arm == ego_arm, (x_nv - ex) * ux + (y_nv - ey) * uy < zero),
    )
    past = ca.logic_and(ca.logic_and(leaves, road == ROAD_CODE["ring"]), s_now > leave_s + length)
    out = ca.logic_or(out, ca.logic_or(behind, past))
    rel = ca.logic_and(any_in, ca.logic_not(out))
    one = ca.Function(
        "mpc_neighbour",
        [row, v, t, e],
        [ca.vertcat(*col_x), ca.vertcat(*col_y), rel, dist, s_now],
    )
    # (a loop over the slots in C, not unrolled: the same operations, a 10x shorter compile)
    many = one.map(f"mpc_neighbours_map{S}", "serial", S, [2, 3], [])
    rows, veh = ca.MX.sym("rows", N_PATH, S), ca.MX.sym("veh", N_VEH, S)
    tm, em = ca.MX.sym("t", K), ca.MX.sym("e", EGO_INPUTS)
    X, Y, rel_s, dist_s, s0_s = many(rows, veh, tm, em)
    return ca.Function(f"mpc_neighbours{S}", [rows, veh, tm, em], [X, Y, rel_s.T, dist_s.T, s0_s.T])
