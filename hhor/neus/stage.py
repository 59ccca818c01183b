"""NeuS training from files: the ``train_neus`` stage (:func:`train_variant`) and trainers built from a scene on disk
(:func:`scene_trainer`) or restored from a saved training (:func:`build_trainer`)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from hhor.config import NeusConfig
from hhor.neus.checkpoint import saved_config
from hhor.neus.data import Scene, load_scene
from hhor.neus.trainer import Trainer


def build_trainer(checkpoint: str | Path, cfg: NeusConfig) -> Trainer:
    """A trainer restored from ``checkpoint`` (``checkpoint.pt`` or ``resume.pt``; scene-free: for inspection) with
    the settings it was trained with (``cfg``'s for rendering, meshing and the device). It builds an optimiser and
    a sampler on an empty scene; :func:`~hhor.neus.checkpoint.load_model` builds only the model (mesh extraction)."""
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    n = state["model"]["appearance.weight"].shape[0]
    empty = Scene(torch.zeros(n, 1, 1, 3, dtype=torch.uint8), torch.zeros(n, 1, 1, dtype=torch.uint8), torch.eye(3),
                  torch.eye(4).expand(n, 4, 4).clone(), state["scale_mat"], np.arange(n), np.arange(0))
    # the training's own settings; no pose polish: it needs the scene's images, and a restored trainer only renders
    cfg = replace(saved_config(state, cfg), pose_polish=0)
    trainer = Trainer(empty, cfg, state["variant"], Path(checkpoint).parent)
    trainer.load(checkpoint)
    return trainer


def scene_trainer(frames_dir, cameras_dir, semantics, out_dir, variant: str, cfg: NeusConfig, threads: int = 2) -> Trainer:
    """Load the scene and build its trainer, on ``threads`` CPU threads (nothing trained yet)."""
    torch.set_num_threads(threads)
    scene = load_scene(frames_dir, cameras_dir, semantics, cfg.holdout_every, cfg.train_interpolated)
    return Trainer(scene, cfg, variant, out_dir)


def train_variant(frames_dir, cameras_dir, semantics, out_dir, variant: str, cfg: NeusConfig, threads: int = 2) -> dict:
    """Load the scene, train (resuming), write ``cameras.npz``, ``holdout.jpg``, ``metrics.json``, ``checkpoint.pt``;
    returns metrics."""
    trainer = scene_trainer(frames_dir, cameras_dir, semantics, out_dir, variant, cfg, threads)
    if len(trainer.scene.holdout_ids) == 0:  # load_scene holds one out whenever it can; refused before training
        raise ValueError(f"{Path(cameras_dir) / 'cameras.npz'}: no frame to hold out for {Path(out_dir) / 'holdout.jpg'}")
    return trainer.write_outputs(trainer.train())
