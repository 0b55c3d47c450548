"""The B-spline bases of the KAN (:mod:`kdqn_sumo.learning.kan`, paper Sec. III-B, eq. 6) on the
squashed axis: uniform knots, the Cox-de Boor recursion (the reference), the cardinal B-spline,
and the exact change of basis to truncated powers that the layer computes with
(:func:`change_of_basis`, in rational arithmetic, cached per process).
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction

import numpy as np
import torch
from torch import Tensor


def uniform_knots(grid_size: int, spline_order: int, dtype: torch.dtype = torch.float64) -> Tensor:
    """The extended uniform knot vector on [-1, 1]: G + 2k + 1 knots, k beyond each end."""
    h = 2.0 / grid_size
    j = torch.arange(-spline_order, grid_size + spline_order + 1, dtype=dtype)
    return -1.0 + j * h  # (G + 2k + 1,)


def cox_de_boor(u: Tensor, knots: Tensor, spline_order: int) -> Tensor:
    """Reference B-spline bases by the Cox-de Boor recursion (efficient-kan's ``b_splines``).

    Used by the tests to check the fast bases; not used by the layers.

    Args:
        u: points, any shape ``S``.
        knots: the knot vector, ``(G + 2k + 1,)``.
        spline_order: k.

    Returns:
        ``S + (G + k,)`` bases. Intervals are half-open, so the value at the last knot of the
        grid is 0; evaluate inside ``[-1, 1)``.
    """
    x = u.unsqueeze(-1)  # S + (1,)
    t = knots.to(u.dtype)
    bases = ((x >= t[:-1]) & (x < t[1:])).to(u.dtype)  # S + (G + 2k,)
    for p in range(1, spline_order + 1):
        left = (x - t[: -(p + 1)]) / (t[p:-1] - t[: -(p + 1)]) * bases[..., :-1]
        right = (t[p + 1 :] - x) / (t[p + 1 :] - t[1:-p]) * bases[..., 1:]
        bases = left + right  # S + (G + 2k - p,)
    return bases  # S + (G + k,)


def cardinal_bspline(t: Tensor, spline_order: int) -> Tensor:
    """Cardinal B-spline N_k(t) on [0, k+1]: (1/k!) sum_m (-1)^m C(k+1, m) (t - m)_+^k."""
    k = spline_order
    out = torch.zeros_like(t)
    for m in range(k + 2):
        out = out + (-1) ** m * math.comb(k + 1, m) * torch.clamp(t - m, min=0) ** k
    return out / math.factorial(k)


def _feature_points(grid_size: int, spline_order: int) -> tuple[list[Fraction], bool]:
    """Points ``kappa_l`` of the truncated powers spanning the spline space on [-1, 1].

    Odd k: ``|u - kappa|^k`` at the G - 1 interior knots (each adds one kink) and at k + 1
    points at or beyond the ends (pure polynomials there), split between both sides so that the
    features stay small and the change of basis well conditioned. Even k (where |u - kappa|^k
    is a polynomial): the classical ``relu(u - t_l)^k`` at the first G + k knots.
    """
    k, g = spline_order, grid_size
    h = Fraction(2, g)
    knots = [-1 + (j - k) * h for j in range(g + 2 * k + 1)]
    if k % 2 == 1:
        m = (k + 1) // 2
        outside = [-1 - 3 * i * h for i in range(m)] + [1 + 3 * i * h for i in range(m)]
        return knots[k + 1 : g + k] + outside, True  # G - 1 interior knots, k + 1 outside
    return knots[: g + k], False


def _cardinal_exact(t: Fraction, k: int) -> Fraction:
    return sum(
        ((-1) ** m * math.comb(k + 1, m) * max(t - m, Fraction(0)) ** k for m in range(k + 2)),
        Fraction(0),
    ) / math.factorial(k)


@functools.cache
def change_of_basis(grid_size: int, spline_order: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(kappa, D, use_abs)`` with B(u) = P(u) @ D on [-1, 1].

    Solved *exactly* in rational arithmetic (least squares on 4 nb + 1 grid points, which is
    exact because the truncated powers span the spline space) and rounded once to float64, so
    that every process gets bit-identical constants; a floating-point solver (LAPACK) does not
    guarantee that, and a last-bit difference in D makes runs irreproducible.
    """
    k, g = spline_order, grid_size
    nb = g + k
    kappa, use_abs = _feature_points(g, k)
    h = Fraction(2, g)
    knots = [-1 + (j - k) * h for j in range(nb)]
    pts = [-1 + Fraction(2 * s, 4 * nb) for s in range(4 * nb + 1)]

    def feature(u: Fraction, c: Fraction) -> Fraction:
        z = u - c
        return (abs(z) if use_abs else max(z, Fraction(0))) ** k

    feats = [[feature(u, c) for c in kappa] for u in pts]  # (n, nb)
    target = [[_cardinal_exact((u - t) / h, k) for t in knots] for u in pts]  # (n, nb)
    # normal equations (F^T F) D = F^T B, solved by Gauss-Jordan elimination
    a = [[sum((f[i] * f[j] for f in feats), Fraction(0)) for j in range(nb)] for i in range(nb)]
    r = [
        [
            sum((f[i] * b[j] for f, b in zip(feats, target, strict=True)), Fraction(0))
            for j in range(nb)
        ]
        for i in range(nb)
    ]
    for col in range(nb):
        piv = next((row for row in range(col, nb) if a[row][col] != 0), None)
        if piv is None:
            raise RuntimeError("KAN truncated powers do not span the spline space")
        a[col], a[piv], r[col], r[piv] = a[piv], a[col], r[piv], r[col]
        inv = 1 / a[col][col]
        a[col] = [v * inv for v in a[col]]
        r[col] = [v * inv for v in r[col]]
        for row in range(nb):
            if row != col and a[row][col] != 0:
                f = a[row][col]
                a[row] = [x - f * y for x, y in zip(a[row], a[col], strict=True)]
                r[row] = [x - f * y for x, y in zip(r[row], r[col], strict=True)]
    d = np.array([[float(v) for v in row] for row in r])  # (nb, nb), correctly rounded
    # the features must reproduce the bases exactly (on points the solve did not see, too)
    u = np.linspace(-1.0, 1.0, 97)
    z = u[:, None] - np.array([float(c) for c in kappa])[None, :]
    p = (np.abs(z) if use_abs else np.maximum(z, 0.0)) ** k
    ref = cardinal_bspline(
        torch.from_numpy((u[:, None] - np.array([float(t) for t in knots])[None, :]) / float(h)), k
    ).numpy()
    err = float(np.abs(p @ d - ref).max())
    if not err < 1e-9:
        raise RuntimeError(f"KAN change of basis is inexact (residual {err:.2e})")
    kappa_f = np.array([float(c) for c in kappa])
    kappa_f.setflags(write=False)  # shared by every layer through the cache
    d.setflags(write=False)
    return kappa_f, d, use_abs
