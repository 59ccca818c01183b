"""Adam with row-sparse updates for feature tables (Instant-NGP: "skip Adam updates of entries whose gradient is
exactly 0").

A grid table (N, F) gets a gradient only on the vertices that some sample's trilinear interpolation read; a dense
Adam step would still read and write all N rows (and keep moving untouched rows by their decaying momentum). Here a
group with ``row_sparse=True`` updates only the rows with a non-zero gradient, each with its own step count for the
bias correction, so a row first touched late starts like a fresh Adam. Other groups are plain Adam (same formula). A sparse COO gradient (``F.embedding(..., sparse=True)``, uncoalesced)
is summed into a scratch table row by row, so a step costs O(rows read), not O(table size); one whose rows are
already unique and sorted (the fused CPU grid's, :mod:`hhor.neus.trilinear`) is used as it is.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit, prange

from hhor.config import NeusConfig
from hhor.neus.deformation import ObjectMotion


@njit(parallel=True, cache=True)
def _adam_rows(p, state, rows, g, lr, b1, b2, eps):
    """The row-sparse update of :class:`RowSparseAdam` on CPU, in place: ``p`` (N, F), ``state`` (N, 2F + 1)
    [m | v | step], unique ``rows`` (K,) with gradients ``g`` (K, F)."""
    Fd = p.shape[1]
    l1, l2 = np.log(b1), np.log(b2)
    for i in prange(rows.shape[0]):
        row = rows[i]
        k = state[row, 2 * Fd] + 1.0
        state[row, 2 * Fd] = k
        c1, c2 = 1.0 - np.exp(k * l1), 1.0 - np.exp(k * l2)  # 1 − βᵏ
        for f in range(Fd):
            m = b1 * state[row, f] + (1.0 - b1) * g[i, f]
            v = b2 * state[row, Fd + f] + (1.0 - b2) * g[i, f] * g[i, f]
            state[row, f], state[row, Fd + f] = m, v
            p[row, f] -= lr * (m / c1) / (np.sqrt(v / c2) + eps)


class RowSparseAdam(torch.optim.Optimizer):
    """Adam; groups with ``row_sparse=True`` (2-D parameters) update only rows whose gradient is non-zero.

    Update of a row with gradient ``g`` at its ``k``-th touch: ``m ← β₁m + (1−β₁)g``, ``v ← β₂v + (1−β₂)g²``,
    ``p ← p − lr · (m / (1−β₁ᵏ)) / (sqrt(v / (1−β₂ᵏ)) + ε)``. A dense group's ``decay`` ``λ`` first shrinks
    the parameter, ``p ← (1 − lr·λ) p`` (AdamW's decoupled weight decay; 0: off).
    """

    fused_cpu = True  # row-sparse groups on CPU: the numba kernel ``_adam_rows`` (False: the same update in torch ops)

    def __init__(self, params, lr: float = 1e-3, betas=(0.9, 0.99), eps: float = 1e-15):
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps, "row_sparse": False, "decay": 0.0})
        self._scratch: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}  # not in the state dict: zero between steps

    def __setstate__(self, state):
        super().__setstate__(state)
        for group in self.param_groups:  # a state dict saved before ``decay`` existed
            group.setdefault("decay", 0.0)

    def _touched_rows(self, p: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rows with a gradient and their summed gradient (K,), (K, F)."""
        if not g.is_sparse:
            rows = g.ne(0).any(dim=1).nonzero()[:, 0]
            return rows, g.index_select(0, rows)
        ind, val = g._indices()[0], g._values().reshape(-1, p.shape[1])
        if ind.numel() < 2 or bool((ind[1:] > ind[:-1]).all()):  # already coalesced (the fused grid's): rows unique
            return ind, val
        if id(p) not in self._scratch:
            self._scratch[id(p)] = (torch.zeros_like(p), torch.zeros(p.shape[0], dtype=torch.bool, device=p.device))
        acc, touched = self._scratch[id(p)]
        acc.index_add_(0, ind, val)
        touched[ind] = True
        rows = touched.nonzero()[:, 0]
        touched[rows] = False
        gr = acc.index_select(0, rows)
        acc.index_fill_(0, rows, 0.0)
        return rows, gr

    @torch.no_grad()
    def step(self, closure=None):
        for group in self.param_groups:
            b1, b2 = group["betas"]
            lr, eps = group["lr"], group["eps"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                g = p.grad
                if g.is_sparse and not group["row_sparse"]:
                    raise ValueError("RowSparseAdam: a sparse gradient needs a group with row_sparse=True")
                state = self.state[p]
                if group["row_sparse"]:
                    if not state:  # one (N, 2F + 1) table [m | v | step] per parameter: one gather + one scatter per step
                        state["rows"] = torch.zeros(p.shape[0], 2 * p.shape[1] + 1, dtype=p.dtype, device=p.device)
                    rows, gr = self._touched_rows(p, g)
                    if rows.numel() == 0:
                        continue
                    if self.fused_cpu and p.device.type == "cpu" and p.is_contiguous():
                        _adam_rows(p.detach().numpy(), state["rows"].numpy(), rows.numpy(), gr.detach().contiguous().numpy(), lr, b1, b2, eps)
                        continue
                    Fd = p.shape[1]
                    st = state["rows"].index_select(0, rows)
                    mr, vr, kr = st[:, :Fd], st[:, Fd:2 * Fd], st[:, 2 * Fd:]
                    mr.mul_(b1).add_(gr, alpha=1 - b1)
                    vr.mul_(b2).addcmul_(gr, gr, value=1 - b2)
                    kr.add_(1.0)
                    state["rows"].index_copy_(0, rows, st)
                    denom = (vr / (1 - b2**kr)).sqrt_().add_(eps)
                    p[rows] = p.index_select(0, rows).add_(mr / (1 - b1**kr) / denom, alpha=-lr)  # rows are unique
                    continue
                if not state:
                    state["exp_avg"] = torch.zeros_like(p)
                    state["exp_avg_sq"] = torch.zeros_like(p)
                    state["step"] = torch.zeros((), dtype=torch.int32)
                if group["decay"]:
                    p.mul_(1 - lr * group["decay"])
                m, v, k = state["exp_avg"], state["exp_avg_sq"], state["step"]
                k += 1
                kk = int(k)
                m.mul_(b1).add_(g, alpha=1 - b1)
                v.mul_(b2).addcmul_(g, g, value=1 - b2)
                denom = (v / (1 - b2**kk)).sqrt_().add_(eps)
                p.addcdiv_(m, denom, value=-lr / (1 - b1**kk))
        return None


def make_optimizer(model: torch.nn.Module, poses: torch.nn.Module | None, cfg: NeusConfig) -> RowSparseAdam:
    """The :class:`RowSparseAdam` (β = (0.9, 0.99), ε = 1e-15) of a NeuS training of the renderer ``model`` and the
    pose corrections ``poses`` (None: none), one named group each: ``net`` (every other parameter, ``neus.lr``),
    ``grid`` (the grid backend's feature tables, ``neus.grid_lr``, row-sparse), ``motion`` (the object's per-frame
    twists of an ``object_rigid`` deformation) and ``pose`` (the corrections), both ``neus.pose_lr`` with decay
    ``neus.pose_decay``: the object's twists are per-frame se(3) like the pose corrections."""
    grid_params = [p for name, p in model.named_parameters() if name.endswith("grid.table")]
    motion = model.deformation
    motion_params = list(motion.parameters()) if isinstance(motion, ObjectMotion) else []
    own_group = {id(p) for p in grid_params + motion_params}
    groups = [{"params": [p for p in model.parameters() if id(p) not in own_group], "lr": cfg.lr, "name": "net"}]
    if grid_params:
        groups.append({"params": grid_params, "lr": cfg.grid_lr, "name": "grid", "row_sparse": True})
    if motion_params:
        groups.append({"params": motion_params, "lr": cfg.pose_lr, "name": "motion", "decay": cfg.pose_decay})
    if poses is not None:
        groups.append({"params": list(poses.parameters()), "lr": cfg.pose_lr, "name": "pose", "decay": cfg.pose_decay})
    return RowSparseAdam(groups, betas=(0.9, 0.99), eps=1e-15)
