"""Training data of the NeuS stage: frames, cameras and semantic maps, normalised to the bounding sphere.

Inputs (per object):

* ``frames_dir`` — :func:`hhor.frames.extract_frames` output (``images/``, ``frames.json``);
* ``cameras.npz`` — ``K`` (3, 3), ``w2c`` (N, 4, 4) per extracted frame, world = hand-canonical frame, metres;
  optional ``observed`` (N,) bool (tracked cameras: False where the camera was interpolated between detections;
  absent: all True). Frames that are not observed are neither trained on nor held out, unless asked for;
* ``cameras_sphere.npz`` — NeuS layout: ``world_mat_i = K₄·w2c_i`` and ``scale_mat_i`` (the bounding sphere:
  ``x_world = scale_mat · x_normalised``, the unit sphere enclosing hand and object);
* semantics — either a capture's GT ``gt/semantic.npz`` (labels (T, H, W) of the 30 fps video, indexed with
  ``frames.json`` ``source_indices``; forearm 3 -> background) or a directory of PNGs ``000000.png …`` with
  values 0 background, 1 hand, 2 object.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hhor.camera import world_to_camera
from hhor.capture.groundtruth import at_frames, load_ground_truth, load_semantic_at_frames
from hhor.frames import load_frames
from hhor.hand.export import bounding_sphere, neus_cameras, scene_sphere
from hhor.labels import FOREARM
from hhor.video import read_image


@dataclass
class Scene:
    """Frames and cameras in the normalised frame (bounding sphere = unit sphere).

    Attributes:
        images: (N, H, W, 3) uint8. labels: (N, H, W) uint8, 0 bg / 1 hand / 2 object.
        forearm: (N, H, W) bool, the maps' forearm pixels (label 3; background in ``labels``), or None.
        K: (3, 3) float32. c2w: (N, 4, 4) float32, normalised frame. scale_mat: (4, 4) float64, normalised -> world.
        train_ids, holdout_ids: frame indices; every ``holdout_every``-th frame is held out; frames with an
        interpolated camera are in neither (unless the scene was loaded with ``use_interpolated``).
    """

    images: torch.Tensor
    labels: torch.Tensor
    K: torch.Tensor
    c2w: torch.Tensor
    scale_mat: np.ndarray
    train_ids: np.ndarray
    holdout_ids: np.ndarray
    forearm: torch.Tensor | None = None

    @property
    def hw(self) -> tuple[int, int]:
        return int(self.images.shape[1]), int(self.images.shape[2])

    @property
    def observed(self) -> np.ndarray:
        """(N,) bool: the frames taking part (trained on or held out)."""
        return np.isin(np.arange(len(self.images)), np.concatenate([self.train_ids, self.holdout_ids]))


def write_cameras(out_dir: str | Path, K: np.ndarray, w2c: np.ndarray, points: np.ndarray, margin: float) -> None:
    """Write ``cameras.npz`` and ``cameras_sphere.npz`` (the tracking stage's layouts, :mod:`hhor.hand.export`)
    for cameras ``w2c`` (N, 4, 4), with the bounding sphere of ``points`` (P, 3) enlarged by ``margin``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez(out_dir / "cameras.npz", K=K, w2c=w2c)
    np.savez(out_dir / "cameras_sphere.npz", **neus_cameras(K, w2c, *bounding_sphere(points, margin)))


def write_groundtruth_cameras(capture_npz: str | Path, frames_dir: str | Path, fit_path: str | Path, out_dir: str | Path,
                              margin: float = 1.5) -> None:
    """``cameras.npz`` and ``cameras_sphere.npz`` (the tracking stage's layouts, :mod:`hhor.hand.export`) of a
    synthetic capture's true cameras (``gt/capture.npz``) at the extracted frames: the oracle's cameras.

    The bounding sphere is built as for the tracked cameras, from the hand fit at ``fit_path`` and ``margin``
    (:func:`hhor.hand.export.scene_sphere`): no ground-truth shape decides the scene's extent.
    """
    capture_npz = Path(capture_npz)
    gt = load_ground_truth(capture_npz.parents[1])
    idx = json.loads((Path(frames_dir) / "frames.json").read_text())["source_indices"]
    w2c = at_frames(gt, idx, str(capture_npz))["w2c"]
    with np.load(fit_path) as fit:
        fit_w2c = world_to_camera(fit["R"], fit["T"])
        vertices, observed = fit["vertices"], fit["observed"]
    if len(fit_w2c) != len(w2c):
        raise ValueError(f"{fit_path} has {len(fit_w2c)} frames, {frames_dir} {len(w2c)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez(out_dir / "cameras.npz", K=gt["K"], w2c=w2c)
    centre, radius = scene_sphere(vertices, fit_w2c, w2c, observed, margin)
    np.savez(out_dir / "cameras_sphere.npz", **neus_cameras(gt["K"], w2c, centre, radius))


def load_label_maps(source: str | Path, frames_meta: dict, n_frames: int, hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Labels (N, H, W) uint8 0 bg / 1 hand / 2 object and the forearm (N, H, W) bool, from a GT ``semantic.npz``
    (at the frames' ``source_indices``) or a directory of ``make_masks`` PNG maps; both mark the forearm 3, which
    is background in the labels (the forearm is not the object) and flagged apart (it can hide the object)."""
    source = Path(source)
    if source.suffix == ".npz":
        maps = load_semantic_at_frames(source, frames_meta["source_indices"])
    else:
        files = [source / f"{i:06d}.png" for i in range(n_frames)]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise FileNotFoundError(f"semantic map {missing[0]} does not exist ({len(missing)} of {n_frames} missing)")
        maps = np.stack([read_image(f)[..., 0] for f in files]).astype(np.uint8)  # read_image gives RGB
    if maps.shape != (n_frames, *hw):
        raise ValueError(f"semantic maps {source} have shape {maps.shape}, expected {(n_frames, *hw)}")
    if maps.max() > FOREARM:
        raise ValueError(f"semantic maps {source} hold label {maps.max()}; expected 0 bg, 1 hand, 2 object, 3 forearm")
    forearm = maps == FOREARM
    return np.where(forearm, 0, maps).astype(np.uint8), forearm


def load_semantics(source: str | Path, frames_meta: dict, n_frames: int, hw: tuple[int, int]) -> np.ndarray:
    """(N, H, W) uint8 labels 0/1/2 of :func:`load_label_maps` (the forearm as background)."""
    return load_label_maps(source, frames_meta, n_frames, hw)[0]


def regular_holdout(n: int, every: int) -> np.ndarray:
    """(n,) bool: one frame in ``every``, the middle one of each group (``i % every == every // 2``; none if 0)."""
    ids = np.arange(n)
    return ids % every == every // 2 if every > 0 else np.zeros(n, bool)


def holdout_mask(n: int, every: int, observed: np.ndarray | None = None) -> np.ndarray:
    """(n,) bool: the frames held out for evaluation among the ``observed`` ones (n,) bool (default: all).

    The :func:`regular_holdout` frames that are observed; if that is none of them (a short capture, or the regular
    frames' cameras were not tracked) and at least 2 frames are observed, the middle one of the observed frames
    (``observed_ids[len // 2]``), so that the held-out renders always have a frame. Fewer than 2 observed: none.
    """
    observed = np.ones(n, bool) if observed is None else np.asarray(observed, bool)
    held = regular_holdout(n, every) & observed
    ids = np.flatnonzero(observed)
    if not held.any() and len(ids) >= 2:
        held[ids[len(ids) // 2]] = True
    return held


def load_cameras(path: str | Path, n_frames: int, frames_dir: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K (3, 3), w2c (N, 4, 4) and observed (N,) bool of a ``cameras.npz``, checked against the ``n_frames`` of
    ``frames_dir``."""
    cams = np.load(path)
    K, w2c = cams["K"], cams["w2c"]
    observed = cams["observed"].astype(bool) if "observed" in cams else np.ones(len(w2c), bool)
    if w2c.shape != (n_frames, 4, 4) or K.shape != (3, 3) or observed.shape != (n_frames,):
        raise ValueError(f"{path}: K {K.shape}, w2c {w2c.shape}, observed {observed.shape}; "
                         f"expected (3, 3), ({n_frames}, 4, 4), ({n_frames},) for {frames_dir}")
    if not observed.any():
        raise ValueError(f"{path}: no frame has an observed camera")
    return K, w2c, observed


def load_training_views(frames_dir: str | Path, cameras: str | Path, semantics: str | Path,
                        holdout_every: int = 10, use_interpolated: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The training frames' semantic maps with their cameras (e.g. a trained variant's refined ``cameras.npz``):
    K (3, 3), w2c (N, 4, 4) in metres, labels (N, H, W) uint8; held-out (as :func:`load_scene` with
    ``use_interpolated`` holds them out) and not observed frames left out."""
    meta = json.loads((Path(frames_dir) / "frames.json").read_text())
    n = len(meta["source_indices"])
    K, w2c, observed = load_cameras(cameras, n, frames_dir)
    labels = load_semantics(semantics, meta, n, (int(meta["height"]), int(meta["width"])))
    train = ~holdout_mask(n, holdout_every, observed | use_interpolated) & observed
    return K, w2c[train], labels[train]


def load_scene(frames_dir: str | Path, cameras_dir: str | Path, semantics: str | Path, holdout_every: int = 10,
               use_interpolated: bool = False) -> Scene:
    """Read frames, ``cameras.npz`` + ``cameras_sphere.npz`` from ``cameras_dir`` and semantic maps (see module
    doc); ``use_interpolated`` keeps the frames whose camera is not observed."""
    images, _, meta = load_frames(frames_dir)
    cameras_dir = Path(cameras_dir)
    for name in ("cameras.npz", "cameras_sphere.npz"):
        if not (cameras_dir / name).is_file():
            raise FileNotFoundError(f"{cameras_dir / name} does not exist")
    n = len(images)
    K, w2c, observed = load_cameras(cameras_dir / "cameras.npz", n, frames_dir)
    scale_mat = np.load(cameras_dir / "cameras_sphere.npz")["scale_mat_0"]
    labels, forearm = load_label_maps(semantics, meta, n, images.shape[1:3])
    c2w = np.linalg.inv(w2c)
    c2w[:, :3, 3] = (c2w[:, :3, 3] - scale_mat[:3, 3]) / scale_mat[0, 0]
    ids = np.arange(n)
    use = observed | use_interpolated
    if use.sum() < 2:
        raise ValueError(f"{cameras_dir / 'cameras.npz'}: only {int(use.sum())} of {n} frames has an observed camera; NeuS needs "
                         f"at least 2 (frames to train on and one held out for the held-out renders)")
    holdout = holdout_mask(n, holdout_every, use)
    if not (regular_holdout(n, holdout_every) & use).any():
        print(f"NeuS: none of the frames held out by neus.holdout_every {holdout_every} has an observed camera in "
              f"{cameras_dir / 'cameras.npz'} ({int(use.sum())} of {n} frames observed): holding out frame "
              f"{int(np.flatnonzero(holdout)[0])}, the middle one of the observed frames", file=sys.stderr)
    if not (use & ~holdout).any():
        raise ValueError(f"{cameras_dir / 'cameras.npz'}: no frame to train on ({int(observed.sum())} of {n} observed, "
                         f"every {holdout_every}th held out)")
    return Scene(torch.from_numpy(images), torch.from_numpy(labels), torch.tensor(K, dtype=torch.float32),
                 torch.tensor(c2w, dtype=torch.float32), scale_mat, ids[~holdout & use], ids[holdout & use],
                 torch.from_numpy(forearm))


def pixel_rays(K: torch.Tensor, c2w: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rays through pixel centres ``(u + ½, v + ½)``: origins and unit directions (R, 3); ``c2w`` (R, 4, 4)."""
    d_cam = torch.stack([(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], torch.ones_like(u, dtype=torch.float32)], -1)
    d = (c2w[:, :3, :3] @ d_cam[..., None])[..., 0]
    return c2w[:, :3, 3], d / d.norm(dim=-1, keepdim=True)


def sphere_footprint(K: torch.Tensor, c2w: torch.Tensor, hw: tuple[int, int], radius: float = 1.0) -> np.ndarray:
    """Pixels whose rays cross the sphere of ``radius`` about the origin: (N, H, W) bool for cameras ``c2w`` (N, 4, 4).

    A ray o + t·d (t ≥ 0, unit d) crosses it iff its closest approach ``|o + m·d|``, ``m = max(−o·d, 0)``, is < radius.
    """
    H, W = hw
    v, u = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    out = np.zeros((len(c2w), H, W), bool)
    for i in range(len(c2w)):
        o, d = pixel_rays(K, c2w[i].expand(H * W, 4, 4), u.reshape(-1), v.reshape(-1))
        m = torch.clamp(-(o * d).sum(-1, keepdim=True), min=0.0)
        out[i] = ((o + m * d).norm(dim=-1) < radius).reshape(H, W).numpy()
    return out


def training_pixels(scene: Scene, forearm_unknown: bool = False) -> np.ndarray:
    """(N_train, H, W) bool: the pixels of ``scene``'s training frames that rays may be drawn from: those whose rays
    cross the bounding sphere (:func:`sphere_footprint`), less the forearm's when ``forearm_unknown``
    (``neus.forearm: unknown``: what the forearm hides is not background)."""
    eligible = sphere_footprint(scene.K, scene.c2w[scene.train_ids], scene.hw)
    if forearm_unknown and scene.forearm is not None:
        eligible &= ~scene.forearm[scene.train_ids].numpy()
    return eligible


def look_at_origin(centre: np.ndarray) -> np.ndarray:
    """Camera-to-world (4, 4) of a camera at ``centre`` (3,) looking at the origin: z forward, x right of it
    against the world's y axis, y = z × x."""
    fwd = -centre / np.linalg.norm(centre)
    right = np.cross([0, 1.0, 0], fwd)
    right /= np.linalg.norm(right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, np.cross(fwd, right), fwd], 1)
    T[:3, 3] = centre
    return T


def toy_scene(n_frames: int = 6, size: int = 24) -> Scene:
    """A tiny unit-sphere-normalised scene for tests and benchmarks: a red ball (object, label 2) of radius 0.4
    seen by ``n_frames`` ``size``×``size`` cameras on a ring of radius 3; frame 3 is held out."""
    K = torch.tensor([[size * 1.2, 0, size / 2], [0, size * 1.2, size / 2], [0, 0, 1.0]])
    c2w, images, labels = [], [], []
    v, u = np.mgrid[0:size, 0:size] + 0.5
    for i in range(n_frames):
        a = 2 * math.pi * i / n_frames
        centre = np.array([3 * math.sin(a), 0.0, -3 * math.cos(a)])
        T = look_at_origin(centre)
        d = np.stack([(u - size / 2) / K[0, 0].item(), (v - size / 2) / K[1, 1].item(), np.ones_like(u)], -1) @ T[:3, :3].T
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        b = (d * centre).sum(-1)
        hit = b**2 - (centre @ centre - 0.16) > 0
        img = np.zeros((size, size, 3), np.uint8)
        img[hit] = (200, 40, 40)
        c2w.append(T)
        images.append(img)
        labels.append(np.where(hit, 2, 0).astype(np.uint8))
    ids = np.arange(n_frames)
    return Scene(torch.from_numpy(np.stack(images)), torch.from_numpy(np.stack(labels)), K, torch.tensor(np.stack(c2w), dtype=torch.float32),
                 np.eye(4), ids[ids != 3], ids[ids == 3])
