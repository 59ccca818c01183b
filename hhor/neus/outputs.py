"""What a NeuS training reports and writes: its running totals, held-out renders and PSNR, and its output files.

Outputs in the training's ``out_dir`` (:data:`OUTPUTS`, :func:`write_outputs`): ``cameras.npz`` (refined K, w2c in
metres), ``holdout.jpg`` (held-out renders next to the input), ``metrics.json``, and last ``checkpoint.pt``, the
finished training in compact form (:mod:`hhor.neus.checkpoint`). ``resume.pt`` goes only once all four are there,
so a job that fails while writing them reruns them without training again. ``metrics.json`` carries the totals of
the whole training (:func:`new_totals`, :func:`summary`: time, iterations, mean losses), also when it ran in several
segments (``resumed_at``). Frames never trained on get their per-frame parameters from their time neighbours
first (:func:`fill_untrained_frames`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import torch

from hhor.labels import OBJECT
from hhor.neus.checkpoint import CHECKPOINT_FILE, RESUME_FILE
from hhor.neus.data import Scene, pixel_rays
from hhor.neus.poses import PoseRefinement
from hhor.neus.renderer import NeuSRenderer
from hhor.video import write_image
from hhor.viz import image_grid

OUTPUTS = ("cameras.npz", "holdout.jpg", "metrics.json", CHECKPOINT_FILE)  # write_outputs's files (rule train_neus)

# losses summed over the whole training for metrics.json's mean_losses (the step's terms; psnr etc. are not losses)
LOSS_TERMS = ("loss", "color", "mask", "eikonal", "semantic", "deformation")


def new_totals() -> dict:
    """Running totals of a training, kept in the resumable state so a resumed training reports the whole of it:
    ``seconds`` of training, ``timed_iterations`` (the iterations ``train`` ran in that time), ``steps`` and
    ``loss_sums`` over the joint iterations, ``last`` (the latest step's and polish round's figures) and
    ``resumed_at`` (the iterations at which the training went on from a saved state)."""
    return {"seconds": 0.0, "timed_iterations": 0, "steps": 0, "loss_sums": {}, "last": {}, "resumed_at": []}


def count_step(totals: dict, stats: dict[str, float]) -> None:
    """Add a joint iteration's figures ``stats`` to ``totals`` (:data:`LOSS_TERMS` into the sums, all into ``last``)."""
    sums = totals["loss_sums"]
    for k in LOSS_TERMS:
        if k in stats:
            sums[k] = sums.get(k, 0.0) + stats[k]
    totals["steps"] += 1
    totals["last"] = {**totals["last"], **stats}


def summary(totals: dict, iteration: int) -> dict:
    """The totals of the training so far: ``iterations`` (the iteration reached), ``seconds`` of training and
    ``it_per_s`` over all its segments, ``resumed_at`` (iterations it went on from a saved state at),
    ``mean_losses`` (each loss term's mean over the joint iterations), and the latest step's figures (``loss``,
    ``psnr``, ``s``, ..., the pose polish's ``polish_cost``, ``polish_kept``)."""
    t = totals
    return {**t["last"], "iterations": iteration, "seconds": t["seconds"],
            "it_per_s": t["timed_iterations"] / t["seconds"] if t["seconds"] > 0 else None,
            "resumed_at": list(t["resumed_at"]), "mean_losses": {k: v / t["steps"] for k, v in t["loss_sums"].items()}}


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    """Peak signal-to-noise ratio of images in [0, 1]: ``−10·log10(mean((a − b)²))`` (the mean floored at 1e-10)."""
    return float(-10.0 * torch.log10(((a.detach() - b.detach()) ** 2).mean().clamp(min=1e-10)))


def interpolate_frames(values: torch.Tensor, known: np.ndarray) -> torch.Tensor:
    """Per-frame parameters (N, D) with the rows not in ``known`` (frame indices) replaced by linear
    interpolation along the frame index between the nearest known rows (the nearest one beyond the ends)."""
    known = np.unique(np.asarray(known, np.int64))
    if len(known) == 0:
        return values.clone()
    table = values.detach().double().cpu().numpy()
    frames = np.arange(len(table))
    out = np.stack([np.interp(frames, known, table[known, d]) for d in range(table.shape[1])], 1)
    return torch.from_numpy(out).to(values)


@torch.no_grad()
def fill_untrained_frames(model: NeuSRenderer, poses: PoseRefinement | None, train_ids: np.ndarray) -> None:
    """Give the frames never trained on (not in ``train_ids``: held-out, or with an interpolated camera) the
    per-frame parameters of their time neighbours: appearance code, deformation code and pose correction, linearly
    interpolated between the nearest trained frames (:func:`interpolate_frames`). The video is continuous and
    held-out frames sit between trained ones, so this is what those parameters most likely were (the mean code and
    a zero correction ignore the pose refinement's and the slip's drift). Training never reads these rows."""
    tables = [model.appearance.weight]
    if model.deformation is not None:
        tables.append(model.deformation.latents.weight)
    if poses is not None:
        tables.append(poses.xi)
    for table in tables:
        table.copy_(interpolate_frames(table, train_ids))


def refined_w2c(c2w: torch.Tensor, poses: PoseRefinement | None, scale_mat: np.ndarray) -> np.ndarray:
    """(N, 4, 4) world-to-camera in metres (hand-canonical frame) of the normalised camera-to-world ``c2w`` (N, 4, 4)
    after the pose corrections ``poses`` (None: none), ``scale_mat`` (4, 4) normalised -> metres."""
    with torch.no_grad():
        c2w = c2w if poses is None else poses.refine_all(c2w)
    c2w = c2w.double().cpu().numpy()
    S = scale_mat
    c2w[:, :3, 3] = c2w[:, :3, 3] * S[0, 0] + S[:3, 3]
    return np.linalg.inv(c2w)


@torch.no_grad()
def render_image(model: NeuSRenderer, K: torch.Tensor, cameras: Callable[[torch.Tensor], torch.Tensor], hw: tuple[int, int],
                 frame_id: int, scale: float, chunk: int = 1024) -> dict[str, np.ndarray]:
    """Render frame ``frame_id`` of an ``hw`` = (H, W) scene at ``scale`` × resolution, through intrinsics ``K`` and
    ``cameras`` (frame ids (R,) -> camera-to-world (R, 4, 4), on ``K``'s device), in chunks of ``chunk`` rays:
    rgb (h, w, 3), opacity (h, w), semantic (h, w)."""
    model.eval()
    device = K.device
    H, W = hw
    h, w = max(1, round(H * scale)), max(1, round(W * scale))
    v, u = torch.meshgrid(torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij")
    u, v = ((u.reshape(-1) + 0.5) / scale - 0.5), ((v.reshape(-1) + 0.5) / scale - 0.5)
    fid = torch.full_like(u, frame_id, dtype=torch.long)
    rays_o, rays_d = pixel_rays(K, cameras(fid), u, v)
    parts = {"rgb": [], "opacity": [], "semantic": []}
    for i in range(0, len(u), chunk):
        out = model(rays_o[i:i + chunk], rays_d[i:i + chunk], fid[i:i + chunk], perturb=False)
        for k in parts:
            parts[k].append(out[k])
    rgb = torch.cat(parts["rgb"]).reshape(h, w, 3)
    return {"rgb": rgb.clamp(0, 1).cpu().numpy(), "opacity": torch.cat(parts["opacity"]).reshape(h, w).cpu().numpy(),
            "semantic": torch.cat(parts["semantic"]).argmax(-1).reshape(h, w).cpu().numpy()}


def holdout_renders(scene: Scene, render: Callable[[int, float], dict], scale: float) -> tuple[np.ndarray, list[float], list[float]]:
    """The held-out frames of ``scene`` rendered by ``render(frame_id, scale)`` (:func:`render_image`'s dict): the
    ``holdout.jpg`` grid (input, masked render, opacity per frame) and the per-frame PSNRs over the object+hand
    pixels (labels > 0) and over the object pixels (label 2) of the input at that scale (frames without such
    pixels are left out)."""
    tiles, names, psnrs, psnrs_obj = [], [], [], []
    for fid in scene.holdout_ids:
        r = render(int(fid), scale)
        h, w = r["opacity"].shape
        gt = cv2.resize(scene.images[fid].numpy(), (w, h), interpolation=cv2.INTER_AREA)
        gt_labels = cv2.resize(scene.labels[fid].numpy(), (w, h), interpolation=cv2.INTER_NEAREST)
        fg = gt_labels > 0
        pred = (r["rgb"] * 255).astype(np.uint8)
        if fg.any():
            psnrs.append(psnr(torch.from_numpy(r["rgb"][fg]), torch.from_numpy(gt[fg] / 255.0)))
        obj = gt_labels == OBJECT
        if obj.any():
            psnrs_obj.append(psnr(torch.from_numpy(r["rgb"][obj]), torch.from_numpy(gt[obj] / 255.0)))
        tiles += [gt, np.where(fg[..., None], pred, 0).astype(np.uint8), (np.stack([r["opacity"]] * 3, -1) * 255).astype(np.uint8)]
        names += [f"input {fid}", "render (masked)", "opacity"]
    return image_grid(tiles, names, columns=3), psnrs, psnrs_obj


def write_outputs(out_dir: Path, scene: Scene, w2c: np.ndarray, render: Callable[[int, float], dict], scale: float,
                  head: dict, train_stats: dict, save_checkpoint: Callable[[Path], None], training: str) -> dict:
    """Write a finished training's :data:`OUTPUTS` into ``out_dir``; returns the metrics.

    ``cameras.npz`` (``scene``'s K, the refined ``w2c`` and the observed flags), ``holdout.jpg`` and
    ``metrics.json`` (:func:`holdout_renders` of ``render`` at ``scale``): ``head`` (variant, backend, deformation
    model), held-out PSNR over the object+hand pixels (``holdout_psnr_fg``) and over the object pixels
    (``holdout_psnr_object``), each the mean over held-out frames of the per-frame PSNR (None if none), the
    held-out ids and the number of training frames, and ``train_stats`` (:func:`summary`). Then, last, the compact
    ``checkpoint.pt`` by ``save_checkpoint(path)``, and ``resume.pt`` goes only when all four are there (else a
    RuntimeError naming the ``training`` and the missing files)."""
    np.savez(out_dir / "cameras.npz", K=scene.K.numpy().astype(np.float64), w2c=w2c, observed=scene.observed)
    grid, psnrs, psnrs_obj = holdout_renders(scene, render, scale)
    write_image(out_dir / "holdout.jpg", grid)
    metrics = {**head, "holdout_psnr_fg": float(np.mean(psnrs)) if psnrs else None,
               "holdout_psnr_object": float(np.mean(psnrs_obj)) if psnrs_obj else None,
               "holdout_ids": scene.holdout_ids.tolist(), "train_frames": len(scene.train_ids), **train_stats}
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    save_checkpoint(out_dir / CHECKPOINT_FILE)
    missing = [file for file in OUTPUTS if not (out_dir / file).is_file()]
    if missing:  # resume.pt stays: the rerun writes the outputs again without training
        raise RuntimeError(f"{training}: {', '.join(missing)} not written in {out_dir}; {out_dir / RESUME_FILE} is kept")
    (out_dir / RESUME_FILE).unlink(missing_ok=True)
    return metrics
