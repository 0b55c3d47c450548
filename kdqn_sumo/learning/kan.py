"""Kolmogorov-Arnold Network (KAN) on PyTorch: the Q-network of K-DQN (paper, Sec. III-B).

Every input-output edge ``(i, j)`` of a :class:`KANLinear` layer carries the learnable
univariate function of eq. (6),

    f_ij(x) = alpha_ij * spline(x; theta_ij) + beta_ij * SiLU(x),

where ``spline(x; theta_ij) = sum_b theta_bij B_b(u(x))`` is a B-spline of order ``k`` on a
uniform grid of ``G`` intervals, and output ``j`` is ``bias_j + sum_i f_ij(x_i)`` (eq. 12).
:func:`spline_regularization` is R(theta) of eq. (8); parameter sharing (eq. 9) makes groups of
neurons use their group-mean coefficients.

**Keeping inputs inside the grid.** Outside its grid a B-spline and its gradient vanish, so a
plain spline layer stops learning for inputs that drift out of range. Each layer therefore
squashes its input elementwise, ``u = tanh((x - c) / r)`` with ``c, r`` the centre and
half-width of ``KanConfig.grid_range``, and places the grid uniformly on ``u in [-1, 1]``.
``tanh`` was chosen over LayerNorm (which mixes features, so an edge function would no longer
depend on its own input alone, and maps a single input to 0) and over grid updates from data
(which need statistics, make the layer depend on the data history, and still leave later inputs
outside). The SiLU branch sees the raw ``x``, so no information is lost by the squashing.

**Speed.** On a uniform grid the spline space is also spanned by ``nb = G + k`` truncated powers
``|u - kappa_l|^k`` (odd k; ``relu(u - kappa_l)^k`` for even k) at fixed points ``kappa_l``, so
``B(u) = P(u) @ D`` with a constant ``(nb, nb)`` matrix ``D`` (solved once against the
closed-form cardinal B-spline). A layer thus needs three branch-free elementwise ops on a
``(batch, nb, in)`` tensor (subtract, abs/relu, power) instead of the Cox-de Boor recursion, and
the change of basis moves to the weights, ``W = D @ (alpha * theta)``: one small matmul per step.
The spline branch is then one matmul against ``W``, the SiLU branch one more. (The local closed
form of the k + 1 non-zero bases per input would need an interval index and a gather or scatter
per input; the dense form keeps every step a contiguous elementwise op or a matmul, which is
what is cheap on a CPU at these sizes.) In float64 the bases equal Cox-de Boor to ~1e-13; in
float32 to ~1e-5 (the truncated powers cancel), far below what Q-learning can resolve. The
parameters stay the B-spline coefficients ``theta``, so the optimisation, the regularizer and
the sharing are the ones the paper defines. ``D`` is solved exactly, in rational arithmetic, so
that it is bit-identical in every process (runs and resumed runs reproduce).

At the Q-network's size (batch 64, 35 -> 64 -> 5) a training step costs far more in the number
of torch calls (each a few microseconds of Python, dispatch and cold caches) and in autograd
bookkeeping than in arithmetic, so the code is organised to issue few of them:

* Training: the whole stack is *one* autograd node (:class:`_KANFunction`) whose backward is
  written by hand and does only what the gradients need: ``dW = P^T g``, ``dC = D^T dW``,
  ``dtheta = dC * alpha``, ``dalpha = sum_l dC * theta``, ``dbeta = SiLU(x)^T g``, ``dbias =
  sum g``, and for layers after the first ``dx = SiLU'(x) (g beta^T) + k (1 - u^2)/r sum_l (g
  W^T) Q`` with ``Q = P'/k = z |z|^(k-2)`` kept from the forward (``P = Q z``: no ``pow`` in
  either direction; generic autograd spent most of the step in ``pow``/``abs``/``sgn``
  backward). The first layer's input needs no gradient, so none of that is computed there.
  The node is once differentiable; :meth:`KAN.forward_autograd` is the same function from
  plain differentiable ops (the tests' reference, gradchecked against the node). Sharing
  (eq. 9) runs inside the node (the group mean is its own adjoint). The regularizer (eq. 8)
  has a closed-form gradient (``lambda1 sign(th) + lambda2 w``, ``w`` its constant rank
  weights, through the sharing's adjoint), which :meth:`KAN.add_regularization_grad_` adds
  into the gradient after the loss's backward, without autograd, reusing the forward's shared
  theta; :meth:`KAN.regularization` is the same R as ordinary autograd (the tests' reference).
* Parameters: each layer's ``theta, beta, alpha, bias`` are views of *one* packed parameter
  ``flat``, so Adam, gradient clipping, ``zero_grad`` and gradient accumulation handle two
  tensors for the Q-network instead of eight (fewer Python iterations and kernel launches;
  the gradient of a layer is written straight into one tensor). The state dict still holds
  the four parameters under their own names.
* Inference (acting, and the target network in every update): the fused weight ``[W; beta]``
  is cached until the layer's parameters change, and the features ``[P | SiLU(x)]`` are built
  in a reused buffer, so a layer is one ``addmm``. The cache is keyed on the parameter's
  version counter and on a per-parameter count of optimizer steps (fused Adam updates in place
  without bumping version counters); the target network, which no optimizer steps, keeps its
  cache from one hard update to the next.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.autograd.function import once_differentiable
from torch.optim.optimizer import register_optimizer_step_post_hook

from kdqn_sumo.learning.bspline import change_of_basis


@dataclass(frozen=True)
class KanConfig:
    """Shape and regularization of the KAN Q-network (paper, Sec. III-B)."""

    grid_size: int = 5  # G: number of uniform grid intervals on the squashed axis u in [-1, 1]
    spline_order: int = 3  # k: B-spline order (3 = cubic)
    # [input units] interval of a layer's input mapped by u = tanh((x - c) / r) onto the grid,
    # c and r its centre and half-width; its ends land at u = +-0.76, every input stays inside.
    grid_range: tuple[float, float] = (-1.0, 1.0)
    spline_init_scale: float = 0.1  # std of theta at init, times 1/sqrt(fan_in) (efficient-kan)
    lambda1: float = 0.0  # lambda_1 of eq. (8): weight of sum_i |theta_i| (sparsity)
    lambda2: float = 0.0  # lambda_2 of eq. (8): weight of sum_i sum_{j!=i} |theta_i - theta_j|
    # eq. (9): consecutive neurons of each hidden layer, in groups of this size, use the group
    # mean of their spline coefficients (1 = no sharing). The output layer is never shared: it
    # would tie the Q-values of different actions.
    share_group_size: int = 1

    def __post_init__(self) -> None:
        if self.grid_size < 1:
            raise ValueError(f"grid_size must be >= 1, got {self.grid_size}")
        if not 1 <= self.spline_order <= 7:
            raise ValueError(f"spline_order must be in 1..7, got {self.spline_order}")
        lo, hi = self.grid_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"grid_range must be finite with lo < hi, got {self.grid_range}")
        if self.spline_init_scale < 0:
            raise ValueError("spline_init_scale must be >= 0")
        if self.lambda1 < 0 or self.lambda2 < 0:
            raise ValueError("lambda1 and lambda2 must be >= 0")
        if self.share_group_size < 1:
            raise ValueError(f"share_group_size must be >= 1, got {self.share_group_size}")

    @property
    def n_bases(self) -> int:
        """Number of B-spline bases per edge, G + k."""
        return self.grid_size + self.spline_order


# ------------------------------------------------------------------------------------------------
# Regularization (eq. 8) and sharing (eq. 9)


def _argsort_rows(x: Tensor, dim: int) -> Tensor:
    """``argsort`` of every row along ``dim``, moved to the last dim: ``(..., n)`` int64.

    numpy's argsort (quicksort): an order of magnitude faster than ``torch.sort`` on many short
    rows. Its order of *equal* elements is the one the regularizer has always used (shared
    neurons are tied), and their ranks reach the last bits of R and of its gradient: keep it.
    """
    a = np.moveaxis(x.detach().cpu().numpy(), dim, -1)
    return torch.from_numpy(np.argsort(a, axis=-1))


@functools.cache
def _scatter_table(n: int, dtype: torch.dtype, weights: bool) -> Tensor:
    """``0 .. n-1`` (``weights=False``) or ``2 (2k - n + 1)`` (``weights=True``), k = 0 .. n-1:
    the rank, resp. the pairwise weight, of the element at sorted position k (exact integers)."""
    k = torch.arange(n, dtype=torch.float32).to(dtype)
    return 2.0 * (2.0 * k - (n - 1)) if weights else k


def _scatter_ranked(x: Tensor, dim: int, weights: bool) -> Tensor:
    order = _argsort_rows(x, dim)
    table = _scatter_table(order.shape[-1], x.dtype, weights).expand(order.shape)
    out = torch.empty(order.shape, dtype=x.dtype).scatter_(-1, order, table)
    if dim not in (-1, x.dim() - 1):
        out = out.movedim(-1, dim).contiguous()
    return out.to(device=x.device)


def _ranks(x: Tensor, dim: int) -> Tensor:
    """Position of every element in the ascending order of its row along ``dim`` (no grad)."""
    return _scatter_ranked(x, dim, weights=False)


def _rank_weight(x: Tensor, dim: int) -> Tensor:
    """``2 (2 r_i - n + 1)``, r_i the rank of x_i along ``dim`` (no grad): the weight of x_i in
    :func:`pairwise_abs_diff_sum` (the same values as from :func:`_ranks`, exact integers)."""
    return _scatter_ranked(x, dim, weights=True)


def pairwise_abs_diff_sum(x: Tensor, dim: int = -1, weight: Tensor | None = None) -> Tensor:
    """sum over the other dims of sum_i sum_{j != i} |x_i - x_j| along ``dim``, in O(n log n).

    For sorted values s_0 <= ... <= s_{n-1}, each pair counts twice and
    sum_{i<j} (s_j - s_i) = sum_k (2k - n + 1) s_k; with r_i the rank of x_i that is
    2 sum_i (2 r_i - n + 1) x_i, whose gradient 2 (2 r_i - n + 1) autograd gets for free.
    ``weight``: :func:`_rank_weight` of ``x`` if already computed.
    """
    if weight is None:
        weight = _rank_weight(x, dim)  # same shape as x, constant
    return (x * weight).sum()


def spline_regularization(theta: Tensor, lambda1: float, lambda2: float, dim: int = -1) -> Tensor:
    """R(theta) of eq. (8): lambda1 sum |theta_i| + lambda2 sum_i sum_{j!=i} |theta_i - theta_j|.

    ``dim`` indexes the neurons i, j; theta_i is neuron i's coefficient vector and
    |theta_i - theta_j| its L1 distance to neuron j's, i.e. the pairwise term is summed over
    all other coordinates.
    """
    return lambda1 * theta.abs().sum() + lambda2 * pairwise_abs_diff_sum(theta, dim=dim)


def share_groups(theta: Tensor, group_size: int) -> Tensor:
    """eq. (9): replace the coefficients of each group of ``group_size`` consecutive neurons
    (last dim) by their group mean. Differentiable; the identity for ``group_size == 1``."""
    if group_size == 1:
        return theta
    *lead, n = theta.shape
    g = theta.reshape(*lead, n // group_size, group_size)  # (..., groups, size)
    return g.mean(dim=-1, keepdim=True).expand_as(g).reshape(*lead, n)


# ------------------------------------------------------------------------------------------------
# The training pass: one autograd node for a stack of layers, with a hand-written backward

_tanh_backward = torch.ops.aten.tanh_backward.default  # g * (1 - u^2), one kernel
_silu_backward = torch.ops.aten.silu_backward.default  # g * SiLU'(x), one kernel
_silu_out = torch._C._nn.silu  # F.silu with out=
_PARAM_NAMES = ("theta", "alpha", "beta", "bias")  # the paper's symbols (state dict order)
_N_SAVED = 10  # tensors a layer keeps for the backward (KANLinear._train_forward)


def _power_features(z: Tensor, k: int, use_abs: bool, slope: bool) -> tuple[Tensor, Tensor | None]:
    """Truncated powers ``P = |z|^k`` (odd k) or ``relu(z)^k`` (even k) of ``z = u - kappa``
    and, if ``slope``, ``Q = P'(z) / k`` (``z |z|^(k-2)``, resp. ``relu(z)^(k-1)``), so that
    ``P = Q z``. ``z`` must be a fresh temporary: it is overwritten."""
    if not slope:
        z = z.abs_() if use_abs else z.relu_()
        return (z.pow_(k) if k > 1 else z), None
    if use_abs:
        a = z.abs()
        if k == 1:
            return a, z.sign_()
        q = a.pow_(k - 2).mul_(z) if k > 3 else a.mul_(z)  # z |z|^(k-2)
        return z.mul_(q), q  # z^2 |z|^(k-2) = |z|^k
    r = z.relu_()
    if k == 1:
        return r, (r > 0).to(r.dtype)
    q = r.pow(k - 1) if k > 2 else r  # relu(z)^(k-1)
    return torch.mul(q, r), q


class _KANFunction(torch.autograd.Function):
    """``x -> layers[-1](... layers[0](x))`` for a stack of :class:`KANLinear` layers, each taking
    its packed parameter vector ``flat`` (the inputs after ``layers``). The forward is the
    layers' :meth:`KANLinear.forward_autograd`; the backward does only the work the gradients
    need (see "Speed" in the module docstring) and writes each layer's gradient straight into
    one packed tensor."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, x: Tensor, layers: tuple[KANLinear, ...], *flats: Tensor
    ) -> Tensor:
        ctx.layers = layers
        saved: list[Tensor | None] = list(flats)
        slope = x.requires_grad  # layer 0 needs dL/dx only for an input that wants it
        for layer, flat in zip(layers, flats, strict=True):
            x, s = layer._train_forward(x, flat, slope)
            saved.extend(s)
            slope = True
        # everything through save_for_backward (intermediates too): freed as soon as the
        # backward has run, unless the graph is retained; the parameters' version is checked
        ctx.save_for_backward(*saved)
        return x

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        saved = ctx.saved_tensors
        n = len(ctx.layers)
        need = ctx.needs_input_grad  # (x, layers, *flats)
        grads: list[Tensor | None] = [None] * n
        for i in range(n - 1, -1, -1):
            gflat = torch.empty_like(saved[i]) if need[2 + i] else None
            s = saved[n + _N_SAVED * i : n + _N_SAVED * (i + 1)]
            g = ctx.layers[i]._train_backward(s, g, gflat, i > 0 or need[0])
            grads[i] = gflat
        return (g if need[0] else None, None, *grads)


# ------------------------------------------------------------------------------------------------
# The layer

# The inference cache of a layer is keyed on its parameters' version counter and on how many
# optimizer steps have updated them, because fused optimizers (``Adam(fused=True)``) update the
# parameters in place *without* bumping their version counters. The count is kept per parameter
# (in its ``__dict__``), so that a network that no optimizer steps (the target network) keeps its
# cache until its parameters are written to (``copy_``, ``load_state_dict``).
_STEPS = "_kan_optimizer_steps"


def _count_optimizer_step(optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
    for group in optimizer.param_groups:
        for p in group["params"]:
            d = p.__dict__
            d[_STEPS] = d.get(_STEPS, 0) + 1


register_optimizer_step_post_hook(_count_optimizer_step)


class KANLinear(nn.Module):
    """One KAN layer, ``in_features -> out_features`` (eqs. 6 and 12).

    Parameters (the paper's symbols): ``theta (nb, in, out)`` spline coefficients, ``alpha
    (in, out)`` spline scales, ``beta (in, out)`` SiLU weights, ``bias (out,)``. They are views
    of one packed parameter vector ``flat`` (what the optimizer sees: one tensor per layer, see
    "Speed"); the state dict holds them under their own names.
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        cfg: KanConfig | None = None,
        *,
        share: bool = False,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        if in_features < 1 or out_features < 1:
            raise ValueError("in_features and out_features must be >= 1")
        cfg = cfg if cfg is not None else KanConfig()
        self.in_features = in_features
        self.out_features = out_features
        self.cfg = cfg
        self.group_size = cfg.share_group_size if share else 1
        if out_features % self.group_size:
            raise ValueError(
                f"share_group_size {self.group_size} does not divide layer width {out_features}"
            )
        nb = cfg.n_bases
        self.n_bases = nb
        kappa, d, self._abs = change_of_basis(cfg.grid_size, cfg.spline_order)
        self._kappa64, self._d64 = kappa.reshape(nb, 1), d  # exact values, for any dtype
        self.register_buffer(
            "kappa", torch.tensor(self._kappa64, dtype=torch.float32), persistent=False
        )  # (nb, 1)
        self.register_buffer(
            "basis_change", torch.tensor(d, dtype=torch.float32), persistent=False
        )  # D: (nb, nb)
        lo, hi = cfg.grid_range
        self._centre = 0.5 * (lo + hi)
        self._inv_half_width = 2.0 / (hi - lo)
        self._affine = (lo, hi) != (-1.0, 1.0)
        self._k = cfg.spline_order
        # dL/dx of the spline branch: k (du/dx) / (1 - u^2) = k / half-width
        self._slope_scale = self._k * (self._inv_half_width if self._affine else 1.0)

        # packed rows of ``flat`` (R, out): theta (nb*in rows), beta (in), alpha (in), bias (1);
        # theta and beta adjacent, so that the inference weight [W; beta] and the gradient rows
        # [dW; dbeta] line up with the features [P | SiLU(x)]
        i, o = in_features, out_features
        self._rows = (nb * i, i, i, 1)
        self.flat = nn.Parameter(torch.empty(sum(self._rows), o))
        self._cache: tuple[tuple[int, ...], tuple[Tensor, ...]] | None = None
        self._views: tuple[tuple[int, ...], tuple[Tensor, ...]] | None = None
        self._features: dict[int, tuple[Tensor, Tensor, Tensor]] = {}
        self._shared: tuple[tuple[int, ...], Tensor] | None = None  # (key, shared theta)
        self.reset_parameters(generator)

    # -- parameters -----------------------------------------------------------------------------

    def unpack(self, flat: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Views ``(theta (nb, in, out), alpha (in, out), beta (in, out), bias (out,))`` of a
        packed tensor shaped like ``flat`` (the parameters, their gradient ``flat.grad``, an
        optimizer state, ...)."""
        theta, beta, alpha, bias = torch.split(flat, self._rows)
        nb, o = self.n_bases, self.out_features
        return theta.view(nb, self.in_features, o), alpha, beta, bias.view(o)

    def _param_views(self, flat: Tensor) -> tuple[Tensor, ...]:
        """Autograd-free views of a packed ``flat`` (normally the parameter), cached for its
        storage: (theta (nb, in, out), alpha, beta, bias (1, out), beta^T)."""
        key = (flat.data_ptr(), flat.dtype, flat.shape)
        views = self._views
        if views is None or views[0] != key:
            theta, alpha, beta, bias = self.unpack(flat.detach())
            views = (key, (theta, alpha, beta, bias.view(1, -1), beta.t()))
            self._views = views
        return views[1]

    @property
    def theta(self) -> Tensor:
        """Spline coefficients ``(nb, in, out)`` (a view of ``flat``)."""
        return self.unpack(self._parameters["flat"])[0]

    @property
    def alpha(self) -> Tensor:
        """Spline scales ``(in, out)`` (a view of ``flat``)."""
        return self.unpack(self._parameters["flat"])[1]

    @property
    def beta(self) -> Tensor:
        """SiLU weights ``(in, out)`` (a view of ``flat``)."""
        return self.unpack(self._parameters["flat"])[2]

    @property
    def bias(self) -> Tensor:
        """Output biases ``(out,)`` (a view of ``flat``)."""
        return self.unpack(self._parameters["flat"])[3]

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """beta and bias as ``nn.Linear`` (uniform +-1/sqrt(in)), alpha = 1, theta ~ small noise."""
        theta, alpha, beta, bias = self.unpack(self.flat)
        bound = 1.0 / math.sqrt(self.in_features)
        beta.uniform_(-bound, bound, generator=generator)
        bias.uniform_(-bound, bound, generator=generator)
        alpha.fill_(1.0)
        theta.normal_(0.0, self.cfg.spline_init_scale * bound, generator=generator)
        theta.copy_(share_groups(theta, self.group_size))
        self._cache = None

    def _save_to_state_dict(
        self, destination: dict[str, Any], prefix: str, keep_vars: bool
    ) -> None:
        # the paper's parameters under their own names (as before the packing), views of flat
        flat = self.flat if keep_vars else self.flat.detach()
        for name, value in zip(_PARAM_NAMES, self.unpack(flat), strict=True):
            destination[prefix + name] = value

    def _load_from_state_dict(
        self,
        state_dict: dict[str, Any],
        prefix: str,
        local_metadata: dict[str, Any],
        strict: bool,
        missing_keys: list[str],
        unexpected_keys: list[str],
        error_msgs: list[str],
    ) -> None:
        with torch.no_grad():
            for name, view in zip(_PARAM_NAMES, self.unpack(self.flat), strict=True):
                key = prefix + name
                if key not in state_dict:
                    missing_keys.append(key)
                    continue
                value = state_dict[key]
                if not isinstance(value, Tensor) or value.shape != view.shape:
                    shape = tuple(value.shape) if isinstance(value, Tensor) else type(value)
                    error_msgs.append(
                        f"size mismatch for {key}: copying a param with shape {shape} from "
                        f"checkpoint, the shape in current model is {tuple(view.shape)}."
                    )
                    continue
                view.copy_(value)
        if strict:
            for key in state_dict:
                if key.startswith(prefix) and key[len(prefix) :] not in _PARAM_NAMES:
                    unexpected_keys.append(key)

    def _apply(self, fn: Callable[[Tensor], Tensor], recurse: bool = True) -> KANLinear:
        # .double() etc.: rebuild the constant buffers from float64 rather than cast rounded ones.
        super()._apply(fn, recurse)
        k, d = self.kappa, self.basis_change
        self.kappa = torch.tensor(self._kappa64, dtype=k.dtype, device=k.device)
        self.basis_change = torch.tensor(self._d64, dtype=d.dtype, device=d.device)
        self._cache = self._views = self._shared = None
        self._features = {}
        return self

    def extra_repr(self) -> str:
        c = self.cfg
        return (
            f"in={self.in_features}, out={self.out_features}, G={c.grid_size}, "
            f"k={c.spline_order}, share={self.group_size}"
        )

    # -- the pieces ---------------------------------------------------------------------------

    def squash(self, x: Tensor) -> Tensor:
        """u = tanh((x - c) / r), in (-1, 1): the point on the grid axis."""
        if self._affine:
            x = (x - self._centre) * self._inv_half_width
        return torch.tanh(x)

    def effective_theta(self) -> Tensor:
        """theta after parameter sharing (eq. 9), ``(nb, in, out)``."""
        return share_groups(self.theta, self.group_size)

    def weight(self) -> Tensor:
        """Spline weight in the truncated-power basis, ``W = D @ (alpha * theta)``: (nb*in, out)."""
        nb, i, o = self.n_bases, self.in_features, self.out_features
        c = (self.effective_theta() * self.alpha).view(nb, i * o)  # (nb, in*out)
        return torch.mm(self.basis_change, c).view(nb * i, o)  # (nb*in, out)

    def _powers(self, u: Tensor, inplace: bool) -> Tensor:
        """Truncated powers P(u): (B, in) -> (B, nb, in)."""
        z = torch.sub(u.unsqueeze(1), self.kappa)  # (B, nb, in)
        if self._abs:
            z = z.abs_() if inplace else z.abs()
        else:
            z = z.relu_()  # relu's backward needs only its output: safe in place
        k = self.cfg.spline_order
        if k == 1:
            return z
        return z.pow_(k) if inplace else z.pow(k)

    def bases(self, x: Tensor) -> Tensor:
        """The B-spline bases B_b(u(x)) the layer uses, ``(B, in) -> (B, in, nb)`` (for tests)."""
        p = self._powers(self.squash(x), inplace=False)  # (B, nb, in)
        return torch.einsum("bli,lk->bik", p, self.basis_change)  # (B, in, nb)

    # -- forward --------------------------------------------------------------------------------

    def forward(self, x: Tensor) -> Tensor:
        """``(B, in) -> (B, out)``; under ``torch.no_grad`` the fused weight is cached. With
        autograd, one node with a hand-written backward (once differentiable; see
        :meth:`forward_autograd` for a twice differentiable version)."""
        if not torch.is_grad_enabled():
            return self._infer(x)
        return _KANFunction.apply(x, (self,), self._parameters["flat"])

    def forward_autograd(self, x: Tensor) -> Tensor:
        """The same function as ``forward``, built from plain differentiable ops: the reference
        for the hand-written backward (tests), and twice differentiable."""
        b = x.shape[0]
        p = self._powers(self.squash(x), inplace=False)  # (B, nb, in)
        y = torch.addmm(self.bias, F.silu(x), self.beta)  # (B, out): bias + SiLU branch
        return torch.addmm(y, p.view(b, -1), self.weight())  # (B, out): + spline branch

    def _train_forward(self, x: Tensor, flat: Tensor, slope: bool) -> tuple[Tensor, tuple]:
        """``forward`` (inside :class:`_KANFunction`, no autograd) and what the backward needs;
        ``slope``: keep what dL/dx needs."""
        theta, alpha, beta, bias, beta_t = self._param_views(flat)
        if self.group_size > 1:
            theta = share_groups(theta, self.group_size)
            self._shared = (self._param_key(flat), theta)  # for the regularizer of this step
        nb, n_in, n_out = theta.shape
        b = x.shape[0]
        u = torch.tanh((x - self._centre) * self._inv_half_width if self._affine else x)
        buffers = self._buffers
        p, q = _power_features(
            torch.sub(u.unsqueeze(1), buffers["kappa"]), self._k, self._abs, slope
        )
        p = p.view(b, nb * n_in)  # (B, nb*in)
        sx = F.silu(x)  # (B, in)
        d = buffers["basis_change"]
        w = torch.mm(d, (theta * alpha).view(nb, n_in * n_out)).view(nb * n_in, n_out)
        y = torch.addmm(bias, sx, beta).addmm_(p, w)  # (B, out)
        return y, (x, u, p, q, sx, w, theta, alpha, beta_t, d)

    def _train_backward(
        self, saved: tuple, g: Tensor, gflat: Tensor | None, need_x: bool
    ) -> Tensor | None:
        """Write dL/dflat into ``gflat`` (if given); return dL/dx if ``need_x``."""
        x, u, p, q, sx, w, theta, alpha, beta_t, d = saved
        nb, n_in, n_out = theta.shape
        if gflat is not None:
            gtheta, gbeta, galpha, gbias = torch.split(gflat, self._rows)
            gw = torch.mm(p.t(), g)  # dL/dW: (nb*in, out)
            gc = torch.mm(d.t(), gw.view(nb, n_in * n_out)).view(nb, n_in, n_out)  # dL/dC
            gtheta = gtheta.view(nb, n_in, n_out)
            if self.group_size == 1:
                torch.mul(gc, alpha, out=gtheta)
            else:  # the group mean is its own adjoint
                gtheta.copy_(share_groups(gc * alpha, self.group_size))
            torch.sum(gc.mul_(theta), 0, out=galpha)
            torch.mm(sx.t(), g, out=gbeta)
            torch.sum(g, 0, keepdim=True, out=gbias)
        if not need_x:
            return None
        gp = torch.mm(g, w.t()).view(x.shape[0], nb, n_in)  # dL/dP
        gu = gp.mul_(q).sum(1)  # dL/du / k
        gx = _silu_backward(torch.mm(g, beta_t), x)  # SiLU branch
        return gx.add_(_tanh_backward(gu, u), alpha=self._slope_scale)  # + spline branch

    def invalidate_cache(self) -> None:
        """Drop the cached fused weight. Needed only after editing parameters through ``.data``
        (which bypasses version counting); optimizers, ``copy_`` and ``load_state_dict`` are
        detected."""
        self._cache = self._shared = None

    @staticmethod
    def _param_key(flat: Tensor) -> tuple[int, ...]:
        """What changes whenever the values of ``flat`` may have: optimizer steps, in-place
        edits (version counter), a new storage."""
        return (flat.__dict__.get(_STEPS, 0), flat._version, flat.data_ptr())

    def _fast_state(self) -> tuple[Tensor, Tensor, Tensor]:
        """(``[W; beta]`` (nb*in + in, out), kappa, bias), rebuilt when the parameters may have
        changed: after an optimizer step on them, an in-place edit (version counter) or a new
        storage."""
        flat = self._parameters["flat"]  # dict access: cheaper than Module.__getattr__
        key = self._param_key(flat)
        cache = self._cache
        if cache is None or cache[0] != key:
            with torch.no_grad():
                _, _, beta, bias, _ = self._param_views(flat)
                w = torch.cat([self.weight(), beta])
            cache = (key, (w, self._buffers["kappa"], bias))
            self._cache = cache
        return cache[1]

    def _feature_buffer(self, b: int, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Inference workspace for batch size b: features ``[P | SiLU(x)]`` (b, nb*in + in) and
        views of its two parts; reused from call to call (the output never aliases it)."""
        buf = self._features.get(b)
        if buf is None or buf[0].dtype != x.dtype:
            if len(self._features) >= 4:  # a few batch sizes in use (acting, the replay batch)
                self._features.clear()
            nb, n_in = self.n_bases, self.in_features
            feats = x.new_empty(b, (nb + 1) * n_in)
            p = feats[:, : nb * n_in]
            p = p.view(nb, n_in) if b == 1 else p.view(b, nb, n_in)
            buf = (feats, p, feats[:, nb * n_in :])
            self._features[b] = buf
        return buf

    def _infer(self, x: Tensor) -> Tensor:
        """Forward without autograd, with the cached fused weight (as ``forward`` under no_grad)."""
        w, kappa, bias = self._fast_state()
        b = x.shape[0]
        feats, p, sx = self._feature_buffer(b, x)
        u = torch.tanh((x - self._centre) * self._inv_half_width if self._affine else x)
        # P: (B, nb, in); one state: (1, in) - (nb, 1) -> (nb, in), the same memory layout
        torch.sub(u if b == 1 else u.unsqueeze(1), kappa, out=p)
        p = p.abs_() if self._abs else p.relu_()
        if self._k > 1:
            p.pow_(self._k)
        _silu_out(x, out=sx)
        return torch.addmm(bias, feats, w)  # (B, out) = bias + [P | SiLU(x)] @ [W; beta]

    def regularization(self) -> Tensor:
        """R(theta) of eq. (8) for this layer, the neurons being its outputs (differentiable:
        the reference for :meth:`add_regularization_grad_`)."""
        c = self.cfg
        return spline_regularization(self.effective_theta(), c.lambda1, c.lambda2, dim=-1)

    @torch.no_grad()
    def add_regularization_grad_(self) -> Tensor:
        """:meth:`regularization` without autograd: add dR/dflat into ``flat.grad`` and return
        R. Bit for bit what backpropagating :meth:`regularization` adds and returns.

        With ``th = share_groups(theta)`` and the constant rank weights ``w``, ``R = lambda1
        sum |th| + lambda2 sum th w``, so ``dR/dth = lambda1 sign(th) + lambda2 w``; dR/dtheta
        is the adjoint of the sharing applied to it, in autograd's order of operations: the sum
        over each group (expand's backward), divided by the group size (mean's backward),
        broadcast over the group. Only the theta rows of ``flat.grad`` change.
        """
        c = self.cfg
        flat = self._parameters["flat"]
        theta = self._param_views(flat)[0]
        gs = self.group_size
        if gs == 1:
            th = theta
        else:
            shared = self._shared  # the training forward's, if the parameters are unchanged
            if shared is not None and shared[0] == self._param_key(flat):
                th = shared[1]
            else:
                th = share_groups(theta, gs)
            self._shared = None
        w = _rank_weight(th, -1)
        l1, l2 = c.lambda1, c.lambda2
        value = l1 * th.abs().sum() + l2 * pairwise_abs_diff_sum(th, -1, weight=w)
        grad = flat.grad
        if grad is None:
            grad = flat.grad = torch.zeros_like(flat)
        nb, n_in, n_out = th.shape
        gtheta = grad[: nb * n_in].view(nb, n_in, n_out)  # the theta rows of flat.grad
        # dR/dth = lambda2 w + lambda1 sign(th), each product rounded as autograd's: lambda1
        # sign(th) is exact, so the fused multiply-add rounds once, as the sum of the two does
        g = w.mul_(l2).add_(torch.sign(th), alpha=l1)  # (w is not needed any more)
        if gs == 1:
            gtheta.add_(g)
        else:
            groups = (nb, n_in, n_out // gs, gs)
            gtheta.view(groups).add_(g.view(groups).sum(-1, keepdim=True).div_(gs))
        return value


class KAN(nn.Module):
    """A stack of :class:`KANLinear` layers, e.g. widths (35, 64, 5): the K-DQN Q-network."""

    def __init__(
        self,
        widths: Sequence[int],
        cfg: KanConfig | None = None,
        *,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        cfg = cfg if cfg is not None else KanConfig()
        widths = tuple(int(w) for w in widths)
        if len(widths) < 2:
            raise ValueError(f"a KAN needs at least an input and an output width, got {widths}")
        self.widths = widths
        self.cfg = cfg
        n = len(widths) - 1
        self.layers = nn.ModuleList(
            KANLinear(a, b, cfg, share=i < n - 1, generator=generator)
            for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True))
        )
        self.has_regularization = cfg.lambda1 > 0 or cfg.lambda2 > 0
        self._layer_tuple: tuple[KANLinear, ...] = tuple(self.layers)  # no __getattr__ cost

    def forward(self, x: Tensor) -> Tensor:
        """``(B, in) -> (B, out)``. With autograd, the whole stack is one node of the graph with
        a hand-written backward; under ``torch.no_grad``, the layers' cached inference path."""
        layers = self._layer_tuple
        if torch.is_grad_enabled():
            return _KANFunction.apply(x, layers, *[layer._parameters["flat"] for layer in layers])
        for layer in layers:  # inference: no module-call overhead, cached fused weights
            x = layer._infer(x)
        return x

    def forward_autograd(self, x: Tensor) -> Tensor:
        """``forward`` from plain differentiable ops (reference for tests; twice differentiable)."""
        for layer in self._layer_tuple:
            x = layer.forward_autograd(x)
        return x

    def regularization(self) -> Tensor:
        """R(theta) of eq. (8) summed over the layers (differentiable: the reference for
        :meth:`add_regularization_grad_`)."""
        total = self.layers[0].regularization()
        for layer in self.layers[1:]:
            total = total + layer.regularization()
        return total

    def add_regularization_grad_(self) -> Tensor:
        """R(theta) of eq. (8) without autograd: adds dR/dtheta into the parameters' ``.grad``
        and returns R, bit for bit what ``regularization().backward()`` would add and what
        :meth:`regularization` returns. Call it after the loss's backward and before the
        parameters change (the training forward's shared theta is reused)."""
        layers = self._layer_tuple
        total = layers[0].add_regularization_grad_()
        for layer in layers[1:]:
            total = total + layer.add_regularization_grad_()
        return total
