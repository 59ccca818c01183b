"""Fused CPU kernels (numba) for :class:`~hhor.neus.encodings.MultiResGrid`: the trilinear read of all levels, its
spatial Jacobian, and their backward, in one pass over the points each.

The PyTorch formulation (``MultiResGrid.forward`` on CUDA) builds (P, L, 8) index and weight tensors and a sparse
COO gradient with one row per corner read, which the optimiser then sums row by row: on a 2-core CPU most of a
training step went into those gathers, scatters and small elementwise ops. Here the same values are computed point
by point, and the backward sums the table's gradient straight into a scratch table (levels in parallel: their rows
are disjoint) and returns it **coalesced** (sorted unique rows), which :class:`~hhor.neus.optim.RowSparseAdam`
takes as is.

Same formulas as the PyTorch path (``align_corners=True``, border clamping, level weights ``lw``): per level with
``pos = (x + 1)·(r − 1)/2``, cell ``i0 = clamp(floor(pos), 0, r − 2)``, ``t = clamp(pos − i0, 0, 1)`` and slope
``(r − 1)/2`` inside the grid (0 outside), corner ``c = (cx, cy, cz)`` has weight ``w_c = Πₖ (cₖ ? tₖ : 1 − tₖ)``;
``feat = lw Σ_c w_c T[c]``, ``jac_k = lw Σ_c ∂ₖw_c T[c]``. The backward to ``x`` uses ``∂feat/∂x = jac`` and the
mixed second derivatives ``∂ⱼ∂ₖ w_c`` (j ≠ k; trilinear weights are linear in each coordinate).
Weights are computed in float64 and results stored in the table's dtype.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from numba import njit, prange
from torch.autograd.function import once_differentiable


@njit(inline="always", cache=True)
def _axis(xk, r):
    """Cell index, fraction and slope d(pos)/dx of one coordinate at a level of resolution ``r``. A NaN coordinate
    reads cell 0 with a NaN fraction (NaN features, as a diverged training should see), never outside the table."""
    scale = (r - 1) * 0.5
    pos = (xk + 1.0) * scale
    i0 = np.floor(pos)
    if not i0 >= 0.0:  # also NaN
        i0 = 0.0
    if i0 > r - 2.0:
        i0 = r - 2.0
    t = pos - i0
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    slope = scale if (pos > 0.0 and pos < r - 1.0) else 0.0
    return int(i0), t, slope


@njit(inline="always", cache=True)
def _cell(x, p, r, first_row):
    """Point ``p``'s cell at a level of resolution ``r`` whose rows start at ``first_row``: the row of its corner
    (0, 0, 0), fractions (tx, ty, tz) and slopes (sx, sy, sz)."""
    ix, tx, sx = _axis(x[p, 0], r)
    iy, ty, sy = _axis(x[p, 1], r)
    iz, tz, sz = _axis(x[p, 2], r)
    return first_row + (iz * r + iy) * r + ix, tx, ty, tz, sx, sy, sz


@njit(parallel=True, cache=True)
def _forward(x, table, res, off, lw, jacobian, feat, jac):
    """feat (P, G) [and jac (P, G, 3)] of the active levels ``len(res)``; outputs zero-initialised."""
    P, Fd = x.shape[0], table.shape[1]
    for p in prange(P):
        for level in range(res.shape[0]):
            r = res[level]
            base, tx, ty, tz, sx, sy, sz = _cell(x, p, r, off[level])
            w = lw[level]
            for f in range(Fd):
                s = s0 = s1 = s2 = 0.0
                for c in range(8):
                    cx, cy, cz = c & 1, (c >> 1) & 1, c >> 2
                    vx, vy, vz = (tx if cx else 1.0 - tx), (ty if cy else 1.0 - ty), (tz if cz else 1.0 - tz)
                    v = table[base + cx + (cz * r + cy) * r, f]
                    s += vx * vy * vz * v
                    if jacobian:
                        s0 += (sx if cx else -sx) * vy * vz * v
                        s1 += vx * (sy if cy else -sy) * vz * v
                        s2 += vx * vy * (sz if cz else -sz) * v
                feat[p, level * Fd + f] = w * s
                if jacobian:
                    jac[p, level * Fd + f, 0] = w * s0
                    jac[p, level * Fd + f, 1] = w * s1
                    jac[p, level * Fd + f, 2] = w * s2


@njit(parallel=True, cache=True)
def _backward_table(x, res, off, lw, order, gfeat, gjac, has_jac, acc, touched):
    """Sum the table's gradient into ``acc`` (N, F) and mark its rows in ``touched`` (N,); levels in parallel (their
    rows are disjoint), taken in ``order``."""
    P, Fd = x.shape[0], acc.shape[1]
    for i in prange(order.shape[0]):
        level = order[i]
        r = res[level]
        w = lw[level]
        for p in range(P):
            base, tx, ty, tz, sx, sy, sz = _cell(x, p, r, off[level])
            for c in range(8):
                cx, cy, cz = c & 1, (c >> 1) & 1, c >> 2
                vx, vy, vz = (tx if cx else 1.0 - tx), (ty if cy else 1.0 - ty), (tz if cz else 1.0 - tz)
                row = base + cx + (cz * r + cy) * r
                touched[row] = True
                wc = w * vx * vy * vz
                if has_jac:
                    dx = w * (sx if cx else -sx) * vy * vz
                    dy = w * vx * (sy if cy else -sy) * vz
                    dz = w * vx * vy * (sz if cz else -sz)
                for f in range(Fd):
                    g = wc * gfeat[p, level * Fd + f]
                    if has_jac:
                        g += dx * gjac[p, level * Fd + f, 0] + dy * gjac[p, level * Fd + f, 1] + dz * gjac[p, level * Fd + f, 2]
                    acc[row, f] += g


@njit(parallel=True, cache=True)
def _count(touched, n_rows, block, counts):
    """Touched rows in each block of ``block`` rows of ``touched[:n_rows]``."""
    for b in prange(counts.shape[0]):
        n = 0
        for i in range(b * block, min((b + 1) * block, n_rows)):
            n += touched[i]
        counts[b] = n


@njit(parallel=True, cache=True)
def _collect(acc, touched, n_rows, block, starts, rows, values):
    """Move the touched rows of ``acc[:n_rows]`` into ``rows`` (K,) and ``values`` (K, F) in ascending order (block
    ``b``'s from ``starts[b]`` on); zero them in ``acc`` and ``touched``."""
    for b in prange(starts.shape[0]):
        k = starts[b]
        for i in range(b * block, min((b + 1) * block, n_rows)):
            if touched[i]:
                rows[k] = i
                for f in range(acc.shape[1]):
                    values[k, f] = acc[i, f]
                    acc[i, f] = 0.0
                touched[i] = False
                k += 1


@njit(parallel=True, cache=True)
def _backward_x(x, table, res, off, lw, gfeat, gjac, has_jac, gx):
    """Gradient (P, 3) w.r.t. the points: ``Σ gfeat·jac`` + ``Σ gjac_k · ∂ⱼ jac_k``."""
    P, Fd = x.shape[0], table.shape[1]
    for p in prange(P):
        g0 = g1 = g2 = 0.0
        for level in range(res.shape[0]):
            r = res[level]
            base, tx, ty, tz, sx, sy, sz = _cell(x, p, r, off[level])
            w = lw[level]
            for c in range(8):
                cx, cy, cz = c & 1, (c >> 1) & 1, c >> 2
                vx, vy, vz = (tx if cx else 1.0 - tx), (ty if cy else 1.0 - ty), (tz if cz else 1.0 - tz)
                ux, uy, uz = (sx if cx else -sx), (sy if cy else -sy), (sz if cz else -sz)
                row = base + cx + (cz * r + cy) * r
                dx, dy, dz = w * ux * vy * vz, w * vx * uy * vz, w * vx * vy * uz
                dxy, dxz, dyz = w * ux * uy * vz, w * ux * vy * uz, w * vx * uy * uz
                for f in range(Fd):
                    v = table[row, f]
                    gf = gfeat[p, level * Fd + f]
                    if has_jac:
                        jx, jy, jz = gjac[p, level * Fd + f, 0], gjac[p, level * Fd + f, 1], gjac[p, level * Fd + f, 2]
                        g0 += v * (gf * dx + jy * dxy + jz * dxz)
                        g1 += v * (gf * dy + jx * dxy + jz * dyz)
                        g2 += v * (gf * dz + jx * dxz + jy * dyz)
                    else:
                        g0 += v * gf * dx
                        g1 += v * gf * dy
                        g2 += v * gf * dz
        gx[p, 0], gx[p, 1], gx[p, 2] = g0, g1, g2


_BLOCK = 1 << 16  # rows per task when collecting the touched rows


def _set_threads() -> None:
    numba.set_num_threads(max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS)))


class TrilinearCPU(torch.autograd.Function):
    """``(x (P, 3), table (N, F)) -> feat (P, n_levels·F)`` [, ``jac (P, n_levels·F, 3)``]; levels ≥ ``len(res)``
    are zero. The table's gradient is a coalesced sparse COO tensor (unique sorted rows, (K, F) values).

    ``res``, ``off`` (L,) int64 numpy arrays of the active levels (resolution, first row); ``lw`` (L,) float64 level
    weights; ``xw`` (L,) float64 extra weights of each level's gradient with respect to ``x``; ``scratch`` the
    (acc (N, F), touched (N,)) numpy pair owned by the grid, zero between calls.
    """

    @staticmethod
    def forward(ctx, x, table, res, off, lw, xw, n_levels, jacobian, scratch):
        _set_threads()
        xn, tn = x.detach().contiguous().numpy(), table.detach().numpy()
        G = n_levels * table.shape[1]
        feat = np.zeros((x.shape[0], G), dtype=tn.dtype)
        jac = np.zeros((x.shape[0], G, 3), dtype=tn.dtype) if jacobian else np.zeros((0, 0, 3), dtype=tn.dtype)
        _forward(xn, tn, res, off, lw, jacobian, feat, jac)
        ctx.save_for_backward(x, table)
        ctx.grid_args, ctx.scratch = (res, off, lw, xw), scratch
        ctx.set_materialize_grads(False)
        feat = torch.from_numpy(feat)
        return (feat, torch.from_numpy(jac)) if jacobian else feat

    @staticmethod
    @once_differentiable
    def backward(ctx, gfeat, gjac=None):
        _set_threads()
        x, table = ctx.saved_tensors
        res, off, lw, xw = ctx.grid_args
        P, Fd = x.shape[0], table.shape[1]
        xn = x.detach().contiguous().numpy()
        dtype = table.detach().numpy().dtype
        gf = np.zeros((P, len(res) * Fd), dtype) if gfeat is None else gfeat.detach().contiguous().numpy().astype(dtype, copy=False)
        has_jac = gjac is not None
        gj = gjac.detach().contiguous().numpy().astype(dtype, copy=False) if has_jac else np.zeros((0, 0, 3), dtype)
        grad_x = grad_table = None
        if ctx.needs_input_grad[1]:
            acc, touched = ctx.scratch
            order = np.argsort(-res)  # finest (slowest) level first, one level per task: balanced threads
            with numba.parallel_chunksize(1):
                _backward_table(xn, res, off, lw, order, gf, gj, has_jac, acc, touched)
            n_rows = int(off[-1] + res[-1] ** 3)  # rows of the active levels
            counts = np.zeros(-(-n_rows // _BLOCK), np.int64)
            _count(touched, n_rows, _BLOCK, counts)
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
            rows, values = np.empty(int(counts.sum()), np.int64), np.empty((int(counts.sum()), Fd), dtype)
            _collect(acc, touched, n_rows, _BLOCK, starts, rows, values)
            grad_table = torch.sparse_coo_tensor(torch.from_numpy(rows)[None], torch.from_numpy(values), tuple(table.shape),
                                                 is_coalesced=True, check_invariants=False)
        if ctx.needs_input_grad[0]:
            gx = np.zeros((P, 3), dtype)
            _backward_x(xn, table.detach().numpy(), res, off, lw * xw, gf, gj, has_jac, gx)
            grad_x = torch.from_numpy(gx).to(x.dtype)
        return grad_x, grad_table, None, None, None, None, None, None, None
