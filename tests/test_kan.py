"""The KAN layer (paper, Sec. III-B): bases, eq. (6), regularizer (eq. 8), sharing (eq. 9)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from kdqn_sumo.config import config_from_dict
from kdqn_sumo.errors import UserError
from kdqn_sumo.learning.bspline import change_of_basis, cox_de_boor, uniform_knots
from kdqn_sumo.learning.kan import (
    KAN,
    KanConfig,
    KANLinear,
    _KANFunction,
    _rank_weight,
    _ranks,
    pairwise_abs_diff_sum,
    share_groups,
    spline_regularization,
)
from kdqn_sumo.learning.learner import MLP

ORDERS_AND_GRIDS = [(3, 5), (1, 4), (2, 5), (3, 8), (5, 3)]


def _points(n: int = 301, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Inputs spread over and far beyond the grid, 3 features."""
    x = torch.linspace(-6.0, 6.0, n, dtype=dtype)
    return torch.stack([x, 0.3 * x, torch.tanh(x) * 0.999], dim=1)  # (n, 3)


@pytest.mark.parametrize(("k", "g"), ORDERS_AND_GRIDS)
def test_fast_bases_equal_cox_de_boor(k: int, g: int) -> None:
    layer = KANLinear(3, 2, KanConfig(grid_size=g, spline_order=k)).double()
    x = _points()
    fast = layer.bases(x)  # (n, 3, G + k)
    ref = cox_de_boor(layer.squash(x), uniform_knots(g, k), k)
    assert fast.shape == ref.shape == (x.shape[0], 3, g + k)
    assert (fast - ref).abs().max().item() < 1e-6


def test_fast_bases_float32_close_to_reference() -> None:
    layer = KANLinear(3, 2)  # float32, default k = 3, G = 5
    x = _points(dtype=torch.float32)
    ref = cox_de_boor(layer.squash(x.double()), uniform_knots(5, 3), 3)
    assert (layer.bases(x).double() - ref).abs().max().item() < 2e-5


@pytest.mark.parametrize(("k", "g"), ORDERS_AND_GRIDS)
def test_bases_are_a_nonnegative_partition_of_unity(k: int, g: int) -> None:
    layer = KANLinear(3, 2, KanConfig(grid_size=g, spline_order=k)).double()
    b = layer.bases(_points())
    assert b.min().item() >= -1e-12
    assert (b.sum(-1) - 1.0).abs().max().item() < 1e-12
    # inside the grid exactly k + 1 bases are non-zero (the local support of a B-spline)
    inner = b[(layer.squash(_points()).abs() < 0.99)]
    assert ((inner > 1e-12).sum(-1) <= k + 1).all()


def test_inputs_never_leave_the_grid() -> None:
    """Squashing keeps even huge inputs on the grid: the spline term and its gradient survive."""
    layer = KANLinear(1, 1).double()
    x = torch.tensor([[-1e6], [-30.0], [30.0], [1e6]], dtype=torch.float64)
    u = layer.squash(x)
    assert ((u >= -1.0) & (u <= 1.0)).all()
    assert torch.allclose(layer.bases(x).sum(-1), torch.ones(4, 1, dtype=torch.float64))
    layer(x).sum().backward()
    theta_grad = layer.unpack(layer.flat.grad)[0]
    assert theta_grad.abs().sum().item() > 0


def test_layer_is_eq6_summed_over_inputs() -> None:
    """y_j = bias_j + sum_i alpha_ij spline(x_i; theta_ij) + beta_ij SiLU(x_i), with the
    reference Cox-de Boor bases."""
    torch.manual_seed(0)
    layer = KANLinear(3, 4, KanConfig(spline_init_scale=1.0)).double()
    with torch.no_grad():
        layer.alpha.uniform_(0.5, 1.5)
    x = _points(97)
    bases = cox_de_boor(layer.squash(x), uniform_knots(5, 3), 3)  # (n, in, nb)
    spline = torch.einsum("nib,bio->nio", bases, layer.theta)  # (n, in, out) per edge
    ref = layer.bias + (layer.alpha * spline + layer.beta * F.silu(x)[:, :, None]).sum(1)
    assert (layer(x) - ref).abs().max().item() < 1e-10


def test_gradient_reaches_alpha_beta_theta_and_bias() -> None:
    torch.manual_seed(1)
    net = KAN([3, 5, 2])
    x = torch.randn(16, 3)
    net(x).pow(2).sum().backward()
    for layer in net.layers:
        names = ("theta", "alpha", "beta", "bias")
        grads = dict(zip(names, layer.unpack(layer.flat.grad), strict=True))
        for name, grad in grads.items():
            assert grad.shape == getattr(layer, name).shape
            assert grad.abs().sum().item() > 0, name


def _rich(layer: KANLinear) -> KANLinear:
    """Parameters away from their initial values (alpha = 1 would hide alpha/theta mix-ups)."""
    g = torch.Generator().manual_seed(11)
    with torch.no_grad():
        layer.flat.copy_(torch.randn(layer.flat.shape, generator=g, dtype=layer.flat.dtype))
    return layer


GRAD_CONFIGS = [
    KanConfig(),
    KanConfig(grid_range=(-2.0, 3.0)),  # affine squashing
    KanConfig(spline_order=1, grid_size=4),
    KanConfig(spline_order=2),
    KanConfig(spline_order=4, grid_size=3),
    KanConfig(spline_order=5, grid_size=3),
]


@pytest.mark.parametrize("cfg", GRAD_CONFIGS, ids=lambda c: f"k{c.spline_order}G{c.grid_size}")
@pytest.mark.parametrize("x_grad", [True, False], ids=["input-grad", "no-input-grad"])
def test_hand_written_backward_passes_gradcheck(cfg: KanConfig, x_grad: bool) -> None:
    """float64 gradcheck of the custom autograd node w.r.t. the packed parameters and, as for a
    hidden layer (layer 2 of the Q-network), the input; without input grad as for layer 1."""
    layer = _rich(KANLinear(3, 4, cfg).double())
    x = torch.randn(6, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(12))
    x.requires_grad_(x_grad)
    flat = layer.flat.detach().clone().requires_grad_(True)

    def f(x: torch.Tensor, flat: torch.Tensor) -> torch.Tensor:
        return _KANFunction.apply(x, (layer,), flat)

    assert torch.autograd.gradcheck(f, (x, flat))


def test_hand_written_backward_passes_gradcheck_for_a_shared_stack() -> None:
    """A two-layer stack (one node) with parameter sharing (eq. 9) in the hidden layer."""
    net = KAN([3, 4, 2], KanConfig(share_group_size=2)).double()
    for layer in net.layers:
        _rich(layer)
    x = torch.randn(5, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(13))
    x.requires_grad_(True)
    flats = [layer.flat.detach().clone().requires_grad_(True) for layer in net.layers]

    def f(x: torch.Tensor, *flats: torch.Tensor) -> torch.Tensor:
        return _KANFunction.apply(x, tuple(net.layers), *flats)

    assert torch.autograd.gradcheck(f, (x, *flats))


@pytest.mark.parametrize("share", [1, 4])
def test_fast_path_matches_plain_autograd_in_float32(share: int) -> None:
    """The training path (one node, hand-written backward) against the same function built from
    differentiable torch ops: outputs and gradients agree to float32 rounding, with eq. (8)."""
    cfg = KanConfig(share_group_size=share, lambda1=1e-3, lambda2=1e-4)
    net = KAN([35, 64, 5], cfg, generator=torch.Generator().manual_seed(14))
    for layer in net.layers:
        with torch.no_grad():
            layer.alpha.uniform_(0.5, 1.5)
    x = torch.randn(64, 35, generator=torch.Generator().manual_seed(15))
    target = torch.randn(64, 5, generator=torch.Generator().manual_seed(16))
    grads = []
    for fn in (net.forward, net.forward_autograd):
        net.zero_grad(set_to_none=True)
        y = fn(x)
        loss = F.mse_loss(y, target) + net.regularization()
        loss.backward()
        grads.append((y.detach(), [layer.flat.grad.clone() for layer in net.layers]))
    (y_fast, g_fast), (y_ref, g_ref) = grads
    assert (y_fast - y_ref).abs().max().item() < 1e-5
    for a, b in zip(g_fast, g_ref, strict=True):
        assert (a - b).abs().max().item() < 1e-5 * max(1.0, b.abs().max().item())


def test_gradients_are_correct() -> None:
    torch.manual_seed(2)
    layer = KANLinear(2, 3, KanConfig(spline_init_scale=1.0)).double()
    x = torch.randn(5, 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(layer, (x,))
    assert torch.autograd.gradgradcheck(layer.forward_autograd, (x,))


@pytest.mark.parametrize("fused", [False, True])
def test_inference_path_equals_training_path_and_follows_updates(fused: bool) -> None:
    """The no-grad path caches the fused weight; it must see every parameter update, also from
    a fused optimizer (which does not bump version counters)."""
    torch.manual_seed(3)
    net = KAN([4, 8, 3])
    x = torch.randn(7, 4)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2, fused=fused)
    for _ in range(3):
        with torch.no_grad():
            fast = net(x)
        slow = net(x)
        # one matmul over [P | SiLU(x)] vs. two: equal up to float32 rounding (a few ulps of
        # the largest term; how many depends on the CPU's kernels: 1.1e-6 on one machine here)
        torch.testing.assert_close(fast, slow.detach(), rtol=1e-5, atol=1e-6)
        with torch.no_grad():  # the single-state path (no unsqueeze) agrees as well
            torch.testing.assert_close(net(x[:1]), slow[:1].detach(), rtol=1e-5, atol=1e-6)
        slow.pow(2).mean().backward()
        opt.step()
        opt.zero_grad()
    with torch.no_grad():
        before = net(x)
        net.load_state_dict({k: v + 0.1 for k, v in net.state_dict().items()})
        assert not torch.allclose(before, net(x))


def test_kan_fits_sin_where_a_same_size_mlp_does_not() -> None:
    """sin(3x) on [-pi, pi], fixed seed, same steps and optimizer: KAN 1-8-1 reaches an error
    that neither the MLP 1-8-1 nor an MLP with at least as many parameters gets near."""
    x = torch.linspace(-math.pi, math.pi, 256).view(-1, 1)
    y = torch.sin(3.0 * x)

    def fit(net: torch.nn.Module) -> float:
        opt = torch.optim.Adam(net.parameters(), lr=1e-2)
        for _ in range(600):
            loss = F.mse_loss(net(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        return F.mse_loss(net(x), y).item()

    kan = KAN(
        [1, 8, 1],
        KanConfig(grid_range=(-math.pi, math.pi)),
        generator=torch.Generator().manual_seed(0),
    )
    n_kan = sum(p.numel() for p in kan.parameters())
    wide = (n_kan - 1) // 3 + 1  # an MLP 1-w-1 has 3w + 1 parameters
    mlp_same = MLP([1, 8, 1], generator=torch.Generator().manual_seed(0))
    mlp_big = MLP([1, wide, 1], generator=torch.Generator().manual_seed(0))
    assert sum(p.numel() for p in mlp_big.parameters()) >= n_kan
    err_kan, err_same, err_big = fit(kan), fit(mlp_same), fit(mlp_big)
    assert err_kan < 1e-3
    assert err_kan < err_same / 50
    assert err_kan < err_big / 50


def test_pairwise_term_equals_naive_double_sum() -> None:
    g = torch.Generator().manual_seed(4)
    for shape, dim in (((6,), 0), ((3, 4, 5), -1), ((5, 2, 3), 0)):
        x = torch.randn(*shape, generator=g, dtype=torch.float64)
        d = dim % x.dim()
        # all ordered pairs (i, j); the pairs i == j add 0
        naive = (x.unsqueeze(d) - x.unsqueeze(d + 1)).abs().sum()
        assert torch.allclose(pairwise_abs_diff_sum(x, dim=dim), naive)
    x = torch.tensor([1.0, 1.0, 1.0])  # ties
    assert pairwise_abs_diff_sum(x).item() == 0.0


def test_regularizer_value_and_gradient_match_eq8() -> None:
    g = torch.Generator().manual_seed(5)
    theta = torch.randn(2, 3, 6, generator=g, dtype=torch.float64, requires_grad=True)
    lam1, lam2 = 0.3, 0.07
    r = spline_regularization(theta, lam1, lam2, dim=-1)
    naive = (
        lam1 * theta.abs().sum() + lam2 * (theta.unsqueeze(-1) - theta.unsqueeze(-2)).abs().sum()
    )
    assert torch.allclose(r, naive)
    (g_fast,) = torch.autograd.grad(r, theta)
    (g_naive,) = torch.autograd.grad(naive, theta)
    assert torch.allclose(g_fast, g_naive)


def _ranks_by_numpy_scatter(x: torch.Tensor, dim: int) -> torch.Tensor:
    """The ranks as the regularizer computed them before (numpy scatter of np.argsort)."""
    a = np.moveaxis(x.detach().numpy(), dim, -1)
    n = a.shape[-1]
    order = np.argsort(a, axis=-1).reshape(-1, n)
    rows = order.shape[0]
    ranks = np.empty(rows * n, dtype=np.float32)
    ranks[(order + n * np.arange(rows)[:, None]).ravel()] = np.tile(
        np.arange(n, dtype=np.float32), rows
    )
    ranks = np.moveaxis(ranks.reshape(a.shape), -1, dim)
    return torch.from_numpy(np.ascontiguousarray(ranks)).to(x.dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ranks_keep_numpys_order_of_ties(dtype: torch.dtype) -> None:
    """Shared neurons are tied; their ranks (numpy's order of equal elements) reach the last
    bits of R and of its gradient, so they must not change."""
    g = torch.Generator().manual_seed(9)
    tied = share_groups(torch.randn(8, 35, 64, generator=g, dtype=dtype), 4)
    for x, dim in ((tied, -1), (torch.randn(8, 64, 5, generator=g, dtype=dtype), -1), (tied, 1)):
        ref = _ranks_by_numpy_scatter(x, dim)
        assert torch.equal(_ranks(x, dim), ref)
        n = x.shape[dim]
        assert torch.equal(_rank_weight(x, dim), 2.0 * (2.0 * ref - (n - 1)))
        assert _rank_weight(x, dim).dtype == dtype


@pytest.mark.parametrize(
    ("widths", "share", "lambdas", "dtype"),
    [
        ((35, 64, 5), 4, (1e-5, 1e-6), torch.float32),
        ((35, 64, 5), 4, (1e-5, 1e-6), torch.float64),
        ((5, 12, 6, 3), 3, (1e-2, 1e-3), torch.float32),
        ((5, 8, 3), 1, (0.0, 1e-3), torch.float32),
        ((5, 8, 3), 2, (1e-3, 0.0), torch.float64),
    ],
)
def test_closed_form_regularization_gradient_equals_autograd_bit_for_bit(
    widths: tuple[int, ...], share: int, lambdas: tuple[float, float], dtype: torch.dtype
) -> None:
    cfg = KanConfig(lambda1=lambdas[0], lambda2=lambdas[1], share_group_size=share)
    nets = [KAN(widths, cfg, generator=torch.Generator().manual_seed(2)).to(dtype) for _ in "ab"]
    with torch.no_grad():  # unshared, spread coefficients (sharing is applied in the forward)
        for layer_a, layer_b in zip(nets[0].layers, nets[1].layers, strict=True):
            noise = torch.randn(layer_a.flat.shape, generator=torch.Generator().manual_seed(3))
            layer_a.flat.add_(noise.to(dtype))
            layer_b.flat.copy_(layer_a.flat)
    x = torch.randn(16, widths[0], generator=torch.Generator().manual_seed(4), dtype=dtype)
    ref, fast = nets
    r_ref = ref(x).square().mean() + ref.regularization()
    r_ref.backward()
    loss = fast(x).square().mean()
    loss.backward()
    r_fast = loss.detach() + fast.add_regularization_grad_()
    assert torch.equal(r_ref.detach(), r_fast)
    for p_ref, p_fast in zip(ref.parameters(), fast.parameters(), strict=True):
        assert torch.equal(p_ref.grad, p_fast.grad)
    # without the training forward before it (no shared theta to reuse), and into no gradient
    for net in nets:
        net.zero_grad(set_to_none=True)
    ref.regularization().backward()
    with torch.no_grad():
        fast.layers[0].flat.add_(0.0)  # a new version: the forward's shared theta is stale
    assert torch.equal(ref.regularization().detach(), fast.add_regularization_grad_())
    for p_ref, p_fast in zip(ref.parameters(), fast.parameters(), strict=True):
        assert torch.equal(p_ref.grad, p_fast.grad)


def test_network_regularization_sums_layers() -> None:
    cfg = KanConfig(lambda1=1e-3, lambda2=1e-4)
    net = KAN([3, 4, 2], cfg)
    assert net.has_regularization
    expected = sum(spline_regularization(layer.theta, 1e-3, 1e-4, dim=-1) for layer in net.layers)
    assert torch.allclose(net.regularization(), expected)
    assert not KAN([3, 4, 2]).has_regularization


def test_share_groups_is_the_group_mean() -> None:
    x = torch.arange(12.0).view(1, 12)
    s = share_groups(x, 4)
    assert torch.equal(s[0, :4], torch.full((4,), 1.5))
    assert torch.equal(s[0, 8:], torch.full((4,), 9.5))
    assert share_groups(x, 1) is x


def test_parameter_sharing_makes_group_members_equal() -> None:
    cfg = KanConfig(share_group_size=4)
    net = KAN([3, 8, 2], cfg, generator=torch.Generator().manual_seed(6))
    hidden, out = net.layers
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    x = torch.randn(32, 3, generator=torch.Generator().manual_seed(7))
    for _ in range(5):
        loss = net(x).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    theta = hidden.effective_theta()  # (nb, in, 8)
    for group in (theta[..., :4], theta[..., 4:]):
        assert torch.allclose(group, group[..., :1].expand_as(group))
    assert not torch.allclose(theta[..., 0], theta[..., 4])  # two different groups
    assert out.group_size == 1  # the output layer (Q-values of different actions) is not shared
    with pytest.raises(ValueError, match="does not divide"):
        KAN([3, 6, 2], cfg)


def test_config_validation_and_unknown_keys() -> None:
    with pytest.raises(ValueError):
        KanConfig(grid_size=0)
    with pytest.raises(ValueError):
        KanConfig(grid_range=(1.0, -1.0))
    with pytest.raises(ValueError):
        KanConfig(lambda1=-1.0)
    with pytest.raises(UserError, match="unknown key"):
        config_from_dict(KanConfig, {"grid_sise": 5})
    assert config_from_dict(KanConfig, {"grid_range": [-2, 2]}).grid_range == (-2, 2)


def test_change_of_basis_is_bit_identical_whatever_the_memory_holds() -> None:
    """The constants of the fast bases must not depend on the process state. LAPACK's lstsq,
    used at first, returned a different last bit depending on what the heap held (18 distinct
    results in 200 calls here), which made training runs, and resumed runs, diverge."""
    solve = change_of_basis.__wrapped__  # bypass the per-process cache
    ref = solve(5, 3)[1].tobytes()
    gen = torch.Generator().manual_seed(0)
    junk: list[torch.Tensor] = []
    for _ in range(20):
        junk.append(torch.randn(int(torch.randint(1, 100_000, (1,), generator=gen)), generator=gen))
        del junk[: max(0, len(junk) - 5)]
        assert solve(5, 3)[1].tobytes() == ref
    code = "from kdqn_sumo.learning.bspline import change_of_basis as c; print(c(5, 3)[1].tobytes().hex())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert bytes.fromhex(out.stdout.strip()) == ref


def test_double_keeps_the_exact_change_of_basis() -> None:
    layer = KANLinear(3, 2).double()
    assert layer.kappa.dtype == torch.float64
    x = _points()
    ref = cox_de_boor(layer.squash(x), uniform_knots(5, 3), 3)
    assert (layer.bases(x) - ref).abs().max().item() < 1e-10


def test_initialisation_is_seeded() -> None:
    a = KAN([4, 6, 2], generator=torch.Generator().manual_seed(8))
    b = KAN([4, 6, 2], generator=torch.Generator().manual_seed(8))
    c = KAN([4, 6, 2], generator=torch.Generator().manual_seed(9))
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


def test_target_network_cache_survives_steps_of_another_network() -> None:
    """The cached fused weight of a network that no optimizer steps (the target network) is
    kept across the online network's (fused) optimizer steps and rebuilt after a hard update
    (``copy_``) or a ``load_state_dict``."""
    online = KAN([4, 6, 3], generator=torch.Generator().manual_seed(17))
    target = KAN([4, 6, 3], generator=torch.Generator().manual_seed(18))
    opt = torch.optim.Adam(online.parameters(), lr=1e-2, fused=True)
    x = torch.randn(5, 4, generator=torch.Generator().manual_seed(19))
    with torch.no_grad():
        target(x)
    cached = [layer._cache for layer in target.layers]
    for _ in range(2):
        online(x).pow(2).mean().backward()
        opt.step()
        opt.zero_grad()
        with torch.no_grad():
            target(x)
        assert all(layer._cache is c for layer, c in zip(target.layers, cached, strict=True))
    with torch.no_grad():
        for t, s in zip(target.state_dict().values(), online.state_dict().values(), strict=True):
            t.copy_(s)  # learner.hard_update
        assert (target(x) - online.forward_autograd(x)).abs().max().item() < 1e-6
        target.load_state_dict(KAN([4, 6, 3]).state_dict())
        assert (target(x) - online(x)).abs().max().item() > 1e-4


def test_state_dict_keeps_the_papers_parameters() -> None:
    """The packed storage is an implementation detail: the state dict holds theta, alpha, beta,
    bias per layer (as before the packing), and round-trips."""
    net = KAN([3, 4, 2], generator=torch.Generator().manual_seed(20))
    state = net.state_dict()
    assert list(state) == [
        f"layers.{i}.{name}" for i in (0, 1) for name in ("theta", "alpha", "beta", "bias")
    ]
    assert state["layers.0.theta"].shape == (8, 3, 4)
    assert state["layers.1.bias"].shape == (2,)
    other = KAN([3, 4, 2], generator=torch.Generator().manual_seed(21))
    other.load_state_dict(state)
    pairs = zip(other.state_dict().values(), state.values(), strict=True)
    assert all(torch.equal(a, b) for a, b in pairs)
    with pytest.raises(RuntimeError, match="Missing key"):
        other.load_state_dict({k: v for k, v in state.items() if not k.endswith("alpha")})
    with pytest.raises(RuntimeError, match="Unexpected key"):
        other.load_state_dict({**state, "layers.0.gamma": torch.zeros(1)})
    with pytest.raises(RuntimeError, match="size mismatch"):
        other.load_state_dict({**state, "layers.0.beta": torch.zeros(2, 2)})
