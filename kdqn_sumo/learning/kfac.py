"""K-FAC natural gradient with the ACKTR trust region (Martens & Grosse 2015; Wu et al. 2017).

ACKTR, the paper's third benchmark (Sec. VI), is A2C whose gradient step is replaced by a
natural-gradient step: the Fisher information F of the policy (and the Gauss-Newton matrix of
the value loss) is approximated layer by layer with a Kronecker product, and the step length
is chosen so that the quadratic estimate of the KL divergence between the old and new policy
stays below a bound delta.

For a Linear layer y = W a + b, write W_bar = [W | b] (out x (in + 1)) and a_bar = [a; 1]. With
g = dL/dy the per-sample gradient of the Fisher loss at the layer's output,

    F_layer = E[vec(g a_bar^T) vec(g a_bar^T)^T] ~= A (x) G,   A = E[a_bar a_bar^T], G = E[g g^T]

(vec stacks columns). The damped natural gradient of the layer is

    (A (x) G + damping I)^-1 vec(grad W_bar) = vec(Q_G [(Q_G^T grad Q_A) / (d_G d_A^T + damping)] Q_A^T)

with A = Q_A diag(d_A) Q_A^T and G = Q_G diag(d_G) Q_G^T (:func:`precondition`). The factors are
exponential moving averages over updates (``stat_decay``). The trust region of ACKTR: the step
Delta = -eta F^-1 grad has the quadratic KL estimate 0.5 Delta^T F Delta = 0.5 eta^2 grad^T F^-1 grad,
so eta = min(lr, sqrt(2 kl_clip / grad^T F^-1 grad)) (:func:`kl_step_scale`); a momentum step
follows, with step size lr (1 - momentum) as in the ACKTR reference implementation (OpenAI
baselines, whose clip sqrt(kl_clip / ...) is this one with kl_clip halved).

Written here because no maintained K-FAC package fits: ``kfac-pytorch`` (large-scale,
distributed) is not on the package index this project uses, sb3-contrib has no ACKTR, and
ACKTR needs the statistics of a separate *sampled* Fisher pass, not of the training loss.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import torch
from torch import Tensor, nn


def layer_factors(a: Tensor, g: Tensor, *, bias: bool) -> tuple[Tensor, Tensor]:
    """Batch estimates of the Kronecker factors of one Linear layer.

    Args:
        a: the layer's inputs, (B, in).
        g: gradients of a batch-*mean* loss at the layer's outputs, (B, out); the per-sample
            gradients are ``B * g``.
        bias: whether the layer has a bias (adds the homogeneous coordinate 1 to ``a``).

    Returns:
        A = mean_i a_bar_i a_bar_i^T, (in [+1], in [+1]); G = mean_i (B g_i)(B g_i)^T, (out, out).
    """
    n = a.shape[0]
    if bias:
        a = torch.cat([a, a.new_ones(n, 1)], dim=1)  # (B, in + 1)
    big_a = a.T @ a / n  # (in+1, in+1)
    big_g = (g.T @ g) * n  # (out, out) = mean of (n g_i)(n g_i)^T
    return big_a, big_g


def precondition(grad: Tensor, big_a: Tensor, big_g: Tensor, damping: float) -> Tensor:
    """(A (x) G + damping I)^-1 applied to ``grad`` = [grad W | grad b], (out, in [+1]).

    Computed through the eigendecompositions of A and G, in float64; returned in grad's dtype.
    """
    dtype = grad.dtype
    d_a, q_a = torch.linalg.eigh(big_a.double())  # (n_in,), (n_in, n_in)
    d_g, q_g = torch.linalg.eigh(big_g.double())  # (out,), (out, out)
    d_a, d_g = d_a.clamp_min(0.0), d_g.clamp_min(0.0)  # PSD by construction; drop round-off
    v = q_g.T @ grad.double() @ q_a  # (out, n_in): grad in the eigenbasis
    v = v / (d_g[:, None] * d_a[None, :] + damping)  # the eigenvalues of A (x) G are d_a_j d_g_i
    return (q_g @ v @ q_a.T).to(dtype)


def kl_step_scale(vg: float, lr: float, kl_clip: float) -> float:
    """nu in [0, 1] with step = lr * nu * natural gradient, so that the quadratic KL estimate
    0.5 (lr nu)^2 grad^T F^-1 grad (``vg`` = grad^T F^-1 grad) is at most ``kl_clip``."""
    if not vg > 0.0 or not math.isfinite(vg):
        return 1.0 if vg == 0.0 else 0.0  # a zero gradient moves nothing; a bad one is dropped
    return min(1.0, math.sqrt(2.0 * kl_clip / (lr * lr * vg)))


class KFAC(torch.optim.Optimizer):
    """K-FAC for every ``nn.Linear`` of ``model``, with the ACKTR KL clip and momentum.

    Usage, per update::

        with opt.record_statistics():       # forward + backward of the Fisher loss (a mean)
            fisher_loss(model).backward()
        opt.zero_grad(); loss.backward()    # the real gradient
        opt.step()

    All trainable parameters of ``model`` must belong to its Linear layers. The running
    factors A and G and the momentum buffers live in ``self.state``, so ``state_dict`` /
    ``load_state_dict`` carry them.
    """

    def __init__(
        self,
        model: nn.Module,
        lr: float = 0.25,
        *,
        momentum: float = 0.9,
        damping: float = 1e-2,
        kl_clip: float = 1e-3,
        stat_decay: float = 0.99,
    ) -> None:
        if not lr > 0 or not damping > 0 or not kl_clip > 0:
            raise ValueError("lr, damping and kl_clip must be > 0")
        if not (0.0 <= momentum < 1.0 and 0.0 <= stat_decay < 1.0):
            raise ValueError("momentum and stat_decay must be in [0, 1)")
        self.layers: list[nn.Linear] = [m for m in model.modules() if isinstance(m, nn.Linear)]
        params = [p for m in self.layers for p in m.parameters() if p.requires_grad]
        covered = {id(p) for p in params}
        stray = [n for n, p in model.named_parameters() if p.requires_grad and id(p) not in covered]
        if stray:
            raise ValueError(f"K-FAC covers Linear layers only; not covered: {', '.join(stray)}")
        defaults = {
            "lr": lr,
            "momentum": momentum,
            "damping": damping,
            "kl_clip": kl_clip,
            "stat_decay": stat_decay,
        }
        super().__init__(params, defaults)
        self._recording = False
        self._inputs: dict[nn.Linear, Tensor] = {}
        self._grads: dict[nn.Linear, Tensor] = {}
        self._hooks = [m.register_forward_hook(self._forward_hook) for m in self.layers]
        self.last_scale: float | None = None  # nu of the last step (diagnostics, tests)

    # -- statistics -----------------------------------------------------------------------------

    def _forward_hook(self, module: nn.Module, inputs: tuple[Tensor, ...], output: Tensor) -> None:
        if not self._recording:
            return
        if module in self._inputs:
            raise RuntimeError("K-FAC: a Linear layer was called twice in one Fisher pass")
        self._inputs[module] = inputs[0].detach().reshape(-1, module.in_features)

        def save_grad(grad: Tensor, module: nn.Module = module) -> None:
            self._grads[module] = grad.detach().reshape(-1, module.out_features)

        output.register_hook(save_grad)

    @contextlib.contextmanager
    def record_statistics(self) -> Iterator[None]:
        """Inside: one forward and backward pass of the Fisher loss; on exit the running factors
        A and G of every layer are updated from it."""
        self._inputs.clear()
        self._grads.clear()
        self._recording = True
        try:
            yield
        finally:
            self._recording = False
        missing = [m for m in self.layers if m not in self._grads]
        if missing:
            raise RuntimeError(f"K-FAC: {len(missing)} Linear layer(s) got no Fisher gradient")
        decay = self.param_groups[0]["stat_decay"]
        for m in self.layers:
            big_a, big_g = layer_factors(self._inputs[m], self._grads[m], bias=m.bias is not None)
            st = self.state[m.weight]
            if "A" not in st:  # first statistics: no average yet
                st["A"], st["G"] = big_a.clone(), big_g.clone()
            else:
                st["A"].mul_(decay).add_(big_a, alpha=1.0 - decay)
                st["G"].mul_(decay).add_(big_g, alpha=1.0 - decay)
        self._inputs.clear()
        self._grads.clear()

    # -- the step -------------------------------------------------------------------------------

    def natural_gradients(self) -> dict[nn.Linear, Tensor]:
        """The damped natural gradient [dW | db] of every layer from the current ``.grad``s."""
        damping = self.param_groups[0]["damping"]
        out = {}
        for m in self.layers:
            st = self.state[m.weight]
            if "A" not in st:
                raise RuntimeError("K-FAC: step() before any record_statistics()")
            out[m] = precondition(_layer_grad(m), st["A"], st["G"], damping)
        return out

    @torch.no_grad()
    def step(self, closure=None):  # noqa: ANN001 (torch's signature)
        """theta <- theta - lr (1 - momentum) buf, buf <- momentum buf + nu * natural gradient.

        The (1 - momentum) factor (as in the ACKTR reference code) makes a steady run of equal
        steps move lr * nu * natural gradient each, the step the KL clip was computed for;
        without it momentum would multiply the trust region by 1 / (1 - momentum).
        """
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        group = self.param_groups[0]
        lr, momentum = group["lr"], group["momentum"]
        naturals = self.natural_gradients()
        vg = sum(float((nat * _layer_grad(m)).sum()) for m, nat in naturals.items())
        nu = kl_step_scale(vg, lr, group["kl_clip"])
        self.last_scale = nu
        for m, nat in naturals.items():
            pieces = [(m.weight, nat[:, : m.in_features])]
            if m.bias is not None:
                pieces.append((m.bias, nat[:, m.in_features]))
            for p, d_p in pieces:
                if not p.requires_grad:
                    continue
                d_p = d_p.reshape(p.shape) * nu
                st = self.state[p]
                if momentum > 0.0:
                    buf = st.get("momentum_buffer")
                    if buf is None:
                        buf = st["momentum_buffer"] = d_p.clone()
                    else:
                        buf.mul_(momentum).add_(d_p)
                    d_p = buf
                p.add_(d_p, alpha=-lr * (1.0 - momentum))
        return loss


def _layer_grad(m: nn.Linear) -> Tensor:
    """[grad W | grad b] of a Linear layer, (out, in [+1]); zeros where no gradient."""
    gw = m.weight.grad if m.weight.grad is not None else torch.zeros_like(m.weight)
    if m.bias is None:
        return gw
    gb = m.bias.grad if m.bias.grad is not None else torch.zeros_like(m.bias)
    return torch.cat([gw, gb[:, None]], dim=1)
