"""Neural fields: SDF + feature, colour and semantic heads, behind one interface with two backends.

* :class:`MLPField` — NeuS's network (SDF 8×256, skip at layer 4, PE 6, geometric init, weight norm, Softplus(100);
  colour 4×256 with view PE 4), for fidelity.
* :class:`GridField` — a multi-resolution dense feature grid with small MLPs (the default): an order of magnitude
  faster per sample on CPU and GPU. Its SDF is ``|x| − r₀ + g(x)`` with ``g`` zero at init (geometric init).

Both work in the normalised scene frame (bounding sphere = unit sphere). Normals: analytic (autograd) for the
MLP (double backward for the eikonal term); closed form for the grid — the Jacobian of trilinear interpolation
chained through its one-hidden-layer ReLU MLP (exact, one table read, no double backward).
"""

from __future__ import annotations

import math
from typing import Callable

import torch
from torch import nn

from hhor.neus.encodings import FrequencyEncoding, MultiResGrid

N_CLASSES = 3  # background, hand, object
GeometryFn = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
_TETRA = torch.tensor([[1.0, -1.0, -1.0], [-1.0, -1.0, 1.0], [-1.0, 1.0, -1.0], [1.0, 1.0, 1.0]])


def _mlp(dims: list[int], out_activation: nn.Module | None = None, weight_norm: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        lin = nn.Linear(dims[i], dims[i + 1])
        layers.append(nn.utils.parametrizations.weight_norm(lin) if weight_norm else lin)
        if i < len(dims) - 2:
            layers.append(nn.ReLU())
    if out_activation is not None:
        layers.append(out_activation)
    return nn.Sequential(*layers)


class Field(nn.Module):
    """Interface of a field backend.

    ``geometry(x)`` -> sdf (P, 1), feature (P, feature_dim); ``color(x, normal, view_dir, feature, appearance)``
    -> rgb (P, 3) in [0, 1]; ``semantic(feature)`` -> logits (P, 3); ``set_progress(p, anneal)`` anneals encodings;
    ``gradient_mode`` is ``"autograd"``, ``"finite"`` or ``"analytic"`` (the backend's own
    :meth:`geometry_with_gradient`).
    """

    gradient_mode = "autograd"
    feature_dim: int

    def __init__(self, feature_dim: int, appearance_dim: int, semantic_hidden: int = 64):
        super().__init__()
        self.feature_dim, self.appearance_dim = feature_dim, appearance_dim
        self.semantic_head = _mlp([feature_dim, semantic_hidden, N_CLASSES])

    def geometry(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def color(self, x, normal, view_dir, feature, appearance) -> torch.Tensor:
        raise NotImplementedError

    def semantic(self, feature: torch.Tensor) -> torch.Tensor:
        return self.semantic_head(feature)

    def set_progress(self, progress: float | None, anneal: str = "features") -> None:
        """Coarse-to-fine annealing of the position encoding; None = fully on; ``anneal``: what the weights act on
        (``"features"`` or ``"gradient"``, :mod:`hhor.neus.encodings`)."""

    def fd_step(self) -> float:
        """Finite-difference step (normalised units) for ``gradient_mode == "finite"``."""
        return 1e-3

    def sdf(self, x: torch.Tensor) -> torch.Tensor:
        return self.geometry(x)[0]

    def geometry_with_gradient(self, x: torch.Tensor, create_graph: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """sdf (P, 1), feature (P, F), ∇sdf (P, 3) at ``x`` (P, 3); differentiable when ``create_graph``."""
        return sdf_with_gradient(self.geometry, x, self.gradient_mode, self.fd_step(), create_graph)


def sdf_with_gradient(geometry: GeometryFn, x: torch.Tensor, mode: str, step: float = 1e-3, create_graph: bool = True):
    """SDF, feature and SDF gradient of ``geometry`` at ``x`` (P, 3).

    ``mode="autograd"``: exact ∇f by autograd (``create_graph`` keeps it differentiable for the eikonal term).
    ``mode="finite"``: tetrahedral differences ``∇f ≈ Σ_k v_k f(x + h v_k) / (4h)``, ``v_k`` the 4 vertices of a
    tetrahedron (Neuralangelo); SDF and feature at ``x`` are the means of the 4 evaluations (error O(h²)).
    Only first-order differentiable, which is all the eikonal term needs.

    Returns:
        sdf (P, 1), feature (P, F), gradient (P, 3).
    """
    if mode == "autograd":
        with torch.enable_grad():
            x = x if x.requires_grad else x.detach().requires_grad_(True)
            sdf, feature = geometry(x)
            grad = torch.autograd.grad(sdf, x, torch.ones_like(sdf), create_graph=create_graph)[0]
        return sdf, feature, grad
    if mode != "finite":
        raise ValueError(f"unknown gradient mode {mode!r}")
    evals = [geometry(x + step * vk) for vk in _TETRA.to(x)]
    grad = sum(f * vk for (f, _), vk in zip(evals, _TETRA.to(x))) / (4.0 * step)
    sdf = sum(f for f, _ in evals) / 4.0  # the tetrahedron's centroid is x: f(x) + O(h²)
    feature = sum(h for _, h in evals) / 4.0
    return sdf, feature, grad


class MLPField(Field):
    """NeuS's SDF and colour networks (Wang et al. 2021), with an optional per-frame appearance code."""

    gradient_mode = "autograd"

    def __init__(self, appearance_dim: int = 10, hidden: int = 256, n_layers: int = 8, skip: int = 4, multires: int = 6,
                 color_hidden: int = 256, color_layers: int = 4, multires_view: int = 4, init_radius: float = 0.5):
        super().__init__(feature_dim=hidden, appearance_dim=appearance_dim)
        self.encoding = FrequencyEncoding(3, multires)
        d_in = self.encoding.out_dim
        dims = [d_in] + [hidden] * n_layers + [1 + hidden]
        self.skip = skip
        self.layers = nn.ModuleList()
        for layer in range(len(dims) - 1):
            out_dim = dims[layer + 1] - d_in if layer + 1 == skip else dims[layer + 1]
            lin = nn.Linear(dims[layer], out_dim)
            self._geometric_init(lin, layer, len(dims) - 2, d_in, init_radius)
            self.layers.append(nn.utils.parametrizations.weight_norm(lin))
        self.activation = nn.Softplus(beta=100)
        self.view_encoding = FrequencyEncoding(3, multires_view)
        color_in = 3 + self.view_encoding.out_dim + 3 + hidden + appearance_dim
        self.color_net = _mlp([color_in] + [color_hidden] * color_layers + [3], nn.Sigmoid(), weight_norm=True)

    def _geometric_init(self, lin: nn.Linear, layer: int, last: int, d_in: int, radius: float) -> None:
        """SAL/IGR geometric init: the network starts as the SDF of a sphere of ``radius``."""
        out_dim = lin.out_features
        if layer == last:
            nn.init.normal_(lin.weight, mean=math.sqrt(math.pi) / math.sqrt(lin.in_features), std=1e-4)
            nn.init.constant_(lin.bias, -radius)
            return
        nn.init.constant_(lin.bias, 0.0)
        nn.init.normal_(lin.weight, 0.0, math.sqrt(2) / math.sqrt(out_dim))
        if layer == 0:
            nn.init.constant_(lin.weight[:, 3:], 0.0)
        elif layer == self.skip:
            nn.init.constant_(lin.weight[:, -(d_in - 3):], 0.0)

    def set_progress(self, progress, anneal="features"):
        self.encoding.progress, self.encoding.anneal = progress, anneal

    def geometry(self, x):
        inputs = self.encoding(x)
        h = inputs
        for layer, lin in enumerate(self.layers):
            if layer == self.skip:
                h = torch.cat([h, inputs], dim=-1) / math.sqrt(2)
            h = lin(h)
            if layer < len(self.layers) - 1:
                h = self.activation(h)
        return h[:, :1], h[:, 1:]

    def color(self, x, normal, view_dir, feature, appearance):
        return self.color_net(torch.cat([x, self.view_encoding(view_dir), normal, feature, appearance], dim=-1))


class GridField(Field):
    """Multi-resolution grid + small MLPs: ``f(x) = |x| − r₀ + g([x, grid(x)])``, last layer of ``g`` zero-init.

    ``g`` is ``W₂ ReLU(W₁ u + b₁) + b₂`` on ``u = [x, grid(x)]``, so
    ``∇f = x/|x| + ∂u/∂xᵀ W₁ᵀ (1[W₁u + b₁ > 0] ⊙ W₂[0])`` with ``∂u/∂x = [I; J_grid]`` exactly
    (:meth:`geometry_with_gradient`); every factor is an ordinary tensor op, so the eikonal term back-propagates
    through it to the grid and the MLP without a double backward.
    """

    gradient_mode = "analytic"

    def __init__(self, appearance_dim: int = 10, n_levels: int = 8, features: int = 4, base_resolution: int = 16,
                 finest_resolution: int = 128, hidden: int = 64, feature_dim: int = 15, multires_view: int = 4,
                 color_hidden: int = 64, init_radius: float = 0.5):
        super().__init__(feature_dim=feature_dim, appearance_dim=appearance_dim)
        self.grid = MultiResGrid(n_levels, features, base_resolution, finest_resolution)
        self.init_radius = init_radius
        self.sdf_net = _mlp([3 + self.grid.out_dim, hidden, 1 + feature_dim])
        nn.init.zeros_(self.sdf_net[-1].weight)
        nn.init.zeros_(self.sdf_net[-1].bias)
        self.view_encoding = FrequencyEncoding(3, multires_view)
        color_in = 3 + self.view_encoding.out_dim + 3 + feature_dim + appearance_dim
        self.color_net = _mlp([color_in, color_hidden, color_hidden, 3], nn.Sigmoid())

    def set_progress(self, progress, anneal="features"):
        self.grid.progress, self.grid.anneal = progress, anneal

    def fd_step(self):
        return 1.0 / (self.grid.finest_active_resolution() - 1)  # half a cell of the finest active level

    def geometry(self, x):
        h = self.sdf_net(torch.cat([x, self.grid(x)], dim=-1))
        sdf = x.norm(dim=-1, keepdim=True) - self.init_radius + h[:, :1]
        return sdf, h[:, 1:]

    def geometry_with_gradient(self, x, create_graph=True):
        with torch.set_grad_enabled(create_graph and torch.is_grad_enabled()):
            feat, jac = self.grid(x, jacobian=True)  # (P, G), (P, G, 3)
            lin1, lin2 = self.sdf_net[0], self.sdf_net[2]
            z = torch.nn.functional.linear(torch.cat([x, feat], dim=-1), lin1.weight, lin1.bias)
            h = torch.nn.functional.linear(torch.relu(z), lin2.weight, lin2.bias)
            norm = x.norm(dim=-1, keepdim=True)
            sdf = norm - self.init_radius + h[:, :1]
            v = ((z > 0).to(x.dtype) * lin2.weight[0]) @ lin1.weight  # (P, 3 + G): ∂h₀/∂u
            grad = v[:, :3] + torch.bmm(v[:, None, 3:], jac)[:, 0] + x / norm.clamp(min=1e-8)
        return sdf, h[:, 1:], grad

    def color(self, x, normal, view_dir, feature, appearance):
        return self.color_net(torch.cat([x, self.view_encoding(view_dir), normal, feature, appearance], dim=-1))


def make_field(backend: str, grid_resolution: int = 128, **kwargs) -> Field:
    """Field backend by name: ``"grid"`` (default; ``grid_resolution``: its finest level) or ``"mlp"``."""
    if backend == "grid":
        return GridField(finest_resolution=grid_resolution, **kwargs)
    if backend == "mlp":
        return MLPField(**kwargs)
    raise ValueError(f"unknown field backend {backend!r} (expected 'grid' or 'mlp')")
