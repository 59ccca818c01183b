"""Mesh extraction: marching cubes of the canonical SDF, per-vertex colour and semantic label, in metres.

The PLY has vertex colours and a per-vertex ``label`` property (1 hand, 2 object: argmax of the semantic head over
the two foreground classes, see :func:`vertex_labels`), and is written in the hand-canonical frame
(``x_world = scale_mat · x_normalised``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch
import trimesh
from skimage.measure import marching_cubes



@torch.no_grad()
def sdf_volume(sdf_fn: Callable[[torch.Tensor], torch.Tensor], resolution: int, bound: float = 1.0, chunk: int = 65536,
               device: torch.device | str = "cpu") -> np.ndarray:
    """SDF sampled on a ``resolution``³ grid over [−bound, bound]³ -> (r, r, r) float32 (index order x, y, z)."""
    t = torch.linspace(-bound, bound, resolution, device=device)
    pts = torch.stack(torch.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    return torch.cat([sdf_fn(pts[i:i + chunk]).reshape(-1) for i in range(0, len(pts), chunk)]).reshape((resolution,) * 3).cpu().numpy()


def marching_cubes_sdf(volume: np.ndarray, bound: float = 1.0, level: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Zero level set of a grid SDF over [−bound, bound]³: vertices (V, 3) in that cube, faces (F, 3)."""
    if not (volume.min() < level < volume.max()):
        raise ValueError(f"the SDF has no zero crossing (range {volume.min():.3g}..{volume.max():.3g}): nothing to mesh")
    r = volume.shape[0]
    verts, faces, _, _ = marching_cubes(volume, level, spacing=(2 * bound / (r - 1),) * 3)
    return verts - bound, faces


LABEL_MODES = ("surface", "inside")


@torch.no_grad()
def vertex_labels(field, x: torch.Tensor, normal: torch.Tensor, feature: torch.Tensor, mode: str = "surface",
                  offset: float = 0.0) -> torch.Tensor:
    """Per-vertex label (P,) 1 hand / 2 object: argmax of the semantic head over the two foreground classes.

    ``mode="surface"``: the head on the vertex's own feature (P, F). ``mode="inside"``: on the feature at
    ``x − offset·n`` (unit outward normal ``n`` (P, 3), ``offset`` in normalised units), just inside the surface.
    """
    if mode not in LABEL_MODES:
        raise ValueError(f"unknown label mode {mode!r}; known: {', '.join(LABEL_MODES)}")
    if mode == "inside" and offset > 0:
        feature = field.geometry(x - offset * normal)[1]
    return field.semantic(feature)[:, 1:].argmax(-1) + 1


@torch.no_grad()
def extract_mesh(renderer, scale_mat: np.ndarray, resolution: int, out_path: str | Path | None = None, chunk: int = 65536,
                 label_mode: str = "surface", label_offset: float = 0.0) -> trimesh.Trimesh:
    """Mesh of a trained :class:`~hhor.neus.renderer.NeuSRenderer`'s SDF, in metres, in the cameras' frame.

    With a deformation field the SDF is taken through the warp of the mean frame code, ``f(W(x, ē))`` — the
    geometry as rendered for a frame never trained on — not the bare canonical SDF: the warp has a gauge freedom (a
    common rigid motion of all frames, undone by the canonical shape, renders the same), and it does drift (10 mm in
    600 iterations on the orange capture), which would shift the mesh off the hand frame the cameras live in.
    Colour: the colour head at each vertex viewed along its inward normal with the mean appearance code.
    Labels: :func:`vertex_labels` (``label_mode``, ``label_offset``).
    Returns the mesh (``vertex_attributes['label']``), and writes it as PLY to ``out_path`` if given.
    """
    renderer.eval()
    field = renderer.field
    device = next(renderer.parameters()).device
    warp = lambda p: renderer.warp(p, None)
    volume = sdf_volume(lambda p: field.sdf(warp(p)), resolution, device=device, chunk=chunk)
    verts, faces = marching_cubes_sdf(volume)
    colors, labels = [], []
    for i in range(0, len(verts), chunk):
        x = warp(torch.tensor(verts[i:i + chunk], dtype=torch.float32, device=device))
        # ∇f in the canonical frame (the warp is near-rigid; as in the renderer, its Jacobian is left out)
        _, feature, grad = field.geometry_with_gradient(x, create_graph=False)
        normal = torch.nn.functional.normalize(grad, dim=-1)
        code = renderer.appearance.weight.mean(0, keepdim=True).expand(len(x), -1)
        colors.append(field.color(x, normal, -normal, feature.detach(), code).cpu().numpy())
        labels.append(vertex_labels(field, x, normal, feature.detach(), label_mode, label_offset).cpu().numpy())
    verts_m = verts * scale_mat[0, 0] + scale_mat[:3, 3]
    rgba = np.concatenate([np.clip(np.concatenate(colors) * 255, 0, 255), np.full((len(verts), 1), 255)], 1).astype(np.uint8)
    mesh = trimesh.Trimesh(verts_m, faces, vertex_colors=rgba, process=False)
    mesh.vertex_attributes["label"] = np.concatenate(labels).astype(np.uint8)
    if out_path is not None:
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        mesh.export(out_path)
    return mesh


def mesh_from_checkpoint(checkpoint: str | Path, out_path: str | Path, cfg) -> trimesh.Trimesh:
    """Mesh (PLY, metres, hand-canonical frame) of a ``train_neus`` checkpoint at ``cfg.mesh_resolution``."""
    from hhor.neus.trainer import build_trainer

    trainer = build_trainer(checkpoint, cfg)
    return extract_mesh(trainer.model, trainer.scene.scale_mat, cfg.mesh_resolution, out_path)
