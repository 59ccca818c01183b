"""Mesh extraction: marching cubes of the canonical SDF, per-vertex colour and semantic label, in metres.

The PLY has vertex colours and a per-vertex ``label`` property (1 hand, 2 object: by default the majority vote of
the training frames' semantic maps, :func:`view_label_votes`; else the semantic head, :func:`vertex_labels`), and
is written in the hand-canonical frame (``x_world = scale_mat · x_normalised``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import torch
import trimesh
from skimage.measure import marching_cubes

from hhor.neus.checkpoint import load_model
from hhor.neus.data import load_training_views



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


def view_label_votes(vertices: np.ndarray, faces: np.ndarray, K: np.ndarray, w2c: np.ndarray, labels: np.ndarray,
                     max_views: int = 30, scale: float = 0.5) -> np.ndarray:
    """Per-vertex votes of the semantic maps: (V, 3) counts of label 0/1/2 pixels that see the vertex's faces.

    Each of up to ``max_views`` frames (evenly spread) casts one ray per pixel of its label map resized by ``scale``
    (nearest) through ``K``, ``w2c`` (4, 4) into the mesh (open3d Embree ray casting: occlusion is exact); the
    label of a pixel is a vote for the triangle it hits first, and a vertex sums the votes of its faces.
    Shapes: vertices (V, 3), faces (F, 3), w2c (N, 4, 4), labels (N, H, W) in the frame of ``vertices``.
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)), o3d.core.Tensor(np.asarray(faces, np.uint32)))
    N, H, W = labels.shape
    h, w = max(round(H * scale), 1), max(round(W * scale), 1)
    v, u = np.meshgrid((np.arange(h) + 0.5) * H / h, (np.arange(w) + 0.5) * W / w, indexing="ij")  # full-res pixel coords
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    face_votes = np.zeros((len(faces), 3), np.int64)
    for i in np.unique(np.linspace(0, N - 1, min(max_views, N)).round().astype(int)):
        c2w = np.linalg.inv(w2c[i])
        d = d_cam @ c2w[:3, :3].T
        rays = np.concatenate([np.broadcast_to(c2w[:3, 3], d.shape), d / np.linalg.norm(d, axis=1, keepdims=True)], 1)
        hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["primitive_ids"].numpy().astype(np.int64)
        ok = hit != o3d.t.geometry.RaycastingScene.INVALID_ID
        small = cv2.resize(labels[i], (w, h), interpolation=cv2.INTER_NEAREST).reshape(-1)
        np.add.at(face_votes, (hit[ok], small[ok].astype(np.int64)), 1)
    vertex_votes = np.zeros((len(vertices), 3), np.int64)
    for k in range(3):
        np.add.at(vertex_votes, faces[:, k], face_votes)
    return vertex_votes


@torch.no_grad()
def extract_mesh(renderer, scale_mat: np.ndarray, resolution: int, out_path: str | Path | None = None, chunk: int = 65536,
                 label_mode: str = "surface", label_offset: float = 0.0, views=None) -> trimesh.Trimesh:
    """Mesh of a trained :class:`~hhor.neus.renderer.NeuSRenderer`'s SDF, in metres, in the cameras' frame.

    With a deformation field the SDF is taken through the warp of the mean frame code, ``f(W(x, ē))`` — the
    geometry as rendered for a frame never trained on — not the bare canonical SDF: the warp has a gauge freedom (a
    common rigid motion of all frames, undone by the canonical shape, renders the same), and it does drift (10 mm in
    600 iterations on the orange capture), which would shift the mesh off the hand frame the cameras live in.
    Colour: the colour head at each vertex viewed along its inward normal with the mean appearance code.
    Labels: :func:`vertex_labels` (``label_mode``, ``label_offset``); with ``views`` = (K, w2c (N, 4, 4) in
    metres, labels (N, H, W)) — the training frames' semantic maps — a vertex seen on hand or object pixels gets
    the majority of those two (:func:`view_label_votes`) and only unseen vertices keep the head's label.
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
    label = np.concatenate(labels).astype(np.uint8)
    if views is not None:
        votes = view_label_votes(verts_m, faces, *views)
        seen = votes[:, 1] + votes[:, 2] > 0
        label[seen] = np.where(votes[seen, 2] > votes[seen, 1], 2, 1)
    mesh.vertex_attributes["label"] = label
    if out_path is not None:
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        mesh.export(out_path)
    return mesh


def mesh_from_checkpoint(checkpoint: str | Path, out_path: str | Path, cfg, frames_dir=None, semantics=None,
                         cameras: str | Path | None = None) -> trimesh.Trimesh:
    """Mesh (PLY, metres, hand-canonical frame) of a ``train_neus`` checkpoint at ``cfg.mesh_resolution``.

    The model is restored alone (:func:`~hhor.neus.checkpoint.load_model`, on the CPU), with the settings it was
    trained with. With ``cfg.mesh_labels == "views"`` vertices are labelled by the training frames' semantic maps
    (``frames_dir`` and ``semantics`` as given to training, seen through the variant's refined ``cameras``: the
    ``cameras.npz`` that ``train_neus`` writes beside the checkpoint unless given; the frames held out as in
    training); ``"head"`` uses the semantic head alone.
    """
    trained = load_model(checkpoint, "cpu", cfg)
    views = None
    if cfg.mesh_labels == "views":
        if frames_dir is None or semantics is None:
            raise ValueError("neus.mesh_labels 'views' needs the frames and semantic maps the variant was trained on")
        cameras = Path(checkpoint).parent / "cameras.npz" if cameras is None else cameras
        views = load_training_views(frames_dir, cameras, semantics, trained.config.holdout_every, trained.config.train_interpolated)
    return extract_mesh(trained.renderer, trained.scale_mat, cfg.mesh_resolution, out_path, views=views)
