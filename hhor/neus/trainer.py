"""NeuS training loop: variants, optimiser and schedules, checkpoint/resume, held-out renders.

Variants (paper ablation): ``vanilla`` NeuS on the given cameras; ``camera`` + per-frame pose refinement (BARF
annealing); ``deformation`` + deformation (``neus.deformation_model``); ``deformation_field`` the same with the
paper's per-point SE(3) field whatever the config says; ``ours`` + both and semantics-guided ray sampling. The semantic
head is trained in every variant (the mesh split needs it); only ``ours`` guides the ray sampling with it.

Deviation from the paper's release: with guided sampling the release averaged every loss over the guided batch,
so late in training (80 % object rays) the silhouette loss sees few background rays and the surface inflates.
``neus.guided_weighting: silhouette`` (default) weights the mask and semantic terms per ray by
``π_c / q_c`` (class share among all eligible pixels / guided fraction), which keeps their expectation that of
uniform sampling; the colour loss still concentrates on the object. ``none`` is the release's behaviour.
A second deviation: the guided batches draw their background rays from a band around the hand+object silhouette
(``neus.background_band``, a fraction of the frame's smaller side), not from all the background: the few late
background rays otherwise rarely cross the gaps between fingers and object, and those gaps filled with surface
(default profile, object part's Chamfer in % of the diagonal: orange 3.2 -> 2.3, mean of 4 objects 2.3 -> 2.0;
docs/results/neus.md). The band's rays carry the band's own π, so the weighted losses stay those of uniform sampling
over it.

With pose refinement, ``neus.pose_polish`` adds rounds after the joint iterations that refine the pose corrections
alone against the frozen scene, by Levenberg–Marquardt (:mod:`hhor.neus.pose_polish`, :meth:`Trainer.polish_step`).

Outputs in ``out_dir``: ``cameras.npz`` (refined K, w2c in metres), ``holdout.jpg`` (held-out renders next to the
input), ``metrics.json``, and last ``checkpoint.pt``, the finished training in compact form (model weights, pose
corrections, gate, config: :mod:`hhor.neus.checkpoint`, read by :func:`~hhor.neus.checkpoint.load_model`). While
training, the whole resumable state (with the optimiser's moments, the sampler and RNG states and the running
totals of time and losses) goes every ``checkpoint_every`` iterations and at the end into ``resume.pt`` instead,
which is not a rule output: Snakemake deletes a job's outputs before it runs the job again, so a killed
``train_neus`` job resumes where it stopped only from a file it does not know of. ``write_outputs`` turns it into
``checkpoint.pt`` and deletes it only once every output is written, so a job that fails in ``write_outputs`` reruns
them without training again. Both record the settings that shape the training and a digest of the scene
(:func:`training_fingerprint`). A ``resume.pt`` of other settings or another scene is stale (the job reruns because
they changed) and is dropped, so the training starts afresh; a finished ``checkpoint.pt`` of other settings is an
error, not a result to reuse. ``metrics.json`` carries the totals of the whole training (time, iterations, mean
losses), also when it ran in several segments (``resumed_at``).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from hhor.config import NeusConfig
from hhor.labels import OBJECT
from hhor.neus import losses
from hhor.neus.checkpoint import (CHECKPOINT_FILE, RESUME_FILE, compact_state, fingerprint_differences, save_atomic, saved_config,
                                  training_fingerprint)
from hhor.neus.data import Scene, load_scene, pixel_rays, sphere_footprint
from hhor.neus.deformation import ObjectMotion, make_deformation
from hhor.neus.fields import make_field
from hhor.neus.optim import RowSparseAdam
from hhor.neus.pose_polish import PosePolish
from hhor.neus.poses import PoseRefinement, se3_exp
from hhor.neus.renderer import NeuSRenderer
from hhor.neus.sampler import GuidedRaySampler, silhouette_band
from hhor.video import write_image
from hhor.viz import image_grid


@dataclass(frozen=True)
class Variant:
    """What a variant adds to NeuS; ``deformation_model`` (``field`` or ``object_rigid``) overrides the config's
    ``neus.deformation_model`` (None: the config's)."""

    pose_refinement: bool
    deformation: bool
    guided_sampling: bool
    deformation_model: str | None = None


VARIANTS = {
    "vanilla": Variant(False, False, False),
    "camera": Variant(True, False, False),
    "deformation": Variant(True, True, False),
    # the deformation variant with the paper's per-point SE(3) field whatever neus.deformation_model says, so the
    # ablation can show the field beside the default gated rigid object motion
    "deformation_field": Variant(True, True, False, deformation_model="field"),
    "ours": Variant(True, True, True),
}

OUTPUTS = ("cameras.npz", "holdout.jpg", "metrics.json", CHECKPOINT_FILE)  # Trainer.write_outputs's files (rule train_neus)

# losses summed over the whole training for metrics.json's mean_losses (the step's terms; psnr etc. are not losses)
LOSS_TERMS = ("loss", "color", "mask", "eikonal", "semantic", "deformation")


def new_totals() -> dict:
    """Running totals of a training, kept in the resumable state so a resumed training reports the whole of it:
    ``seconds`` of training, ``timed_iterations`` (the iterations ``train`` ran in that time), ``steps`` and
    ``loss_sums`` over the joint iterations, ``last`` (the latest step's and polish round's figures) and
    ``resumed_at`` (the iterations at which the training went on from a saved state)."""
    return {"seconds": 0.0, "timed_iterations": 0, "steps": 0, "loss_sums": {}, "last": {}, "resumed_at": []}


def pick_device(name: str) -> torch.device:
    """``auto``: CUDA when available, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("neus.device is 'cuda' but no CUDA device is available")
    return torch.device(name)


def s_floor(progress: float, start: float, end: float, until: float) -> float:
    """Scheduled lower bound of NeuS's sharpness ``s``: geometric from ``start`` to ``end`` over the first ``until``
    of training, ``s_min(p) = start·(end/start)^min(p/until, 1)``; 0 (no floor) when ``end`` ≤ 0.

    A learned ``s`` alone barely moves in a short budget (it even drops while the geometry is rough), and a blurry
    density (width ~1/s) with the mask loss pushes the zero level set outwards: the surface comes out inflated.
    """
    if end <= 0:
        return 0.0
    r = min(progress / until, 1.0) if until > 0 else 1.0
    return float(start * (end / start) ** r)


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


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    """Peak signal-to-noise ratio of images in [0, 1]."""
    return float(-10.0 * torch.log10(((a.detach() - b.detach()) ** 2).mean().clamp(min=1e-10)))


class Trainer:
    """Fits a :class:`NeuSRenderer` (+ pose refinement) to a :class:`Scene`."""

    def __init__(self, scene: Scene, cfg: NeusConfig, variant: str, out_dir: str | Path):
        if variant not in VARIANTS:
            raise ValueError(f"unknown NeuS variant {variant!r}; known: {', '.join(VARIANTS)}")
        torch.manual_seed(cfg.seed)
        if VARIANTS[variant].deformation_model is not None:  # the variant's model, in everything recorded too
            cfg = replace(cfg, deformation_model=VARIANTS[variant].deformation_model)
        self.scene, self.cfg, self.variant_name, self.variant = scene, cfg, variant, VARIANTS[variant]
        self.out_dir = Path(out_dir)
        self.device = pick_device(cfg.device)
        n = len(scene.images)
        field = make_field(cfg.backend, grid_resolution=cfg.grid_resolution)
        deformation = make_deformation(cfg.deformation_model, n) if self.variant.deformation else None
        self.model = NeuSRenderer(field, n, deformation, variance_init=cfg.variance_init, n_samples=cfg.n_samples, n_importance=cfg.n_importance,
                                  up_sample_steps=cfg.up_sample_steps, skip_weight=cfg.skip_weight,
                                  eikonal_fraction=cfg.eikonal_fraction, gate_resolution=cfg.gate_resolution).to(self.device)
        if cfg.gate_every < 1:
            raise ValueError(f"neus.gate_every must be >= 1 (iterations between tabulations of the gate), got {cfg.gate_every}")
        self.poses = PoseRefinement(n).to(self.device) if self.variant.pose_refinement else None
        grid_params = [p for name, p in self.model.named_parameters() if name.endswith("grid.table")]
        # the object's per-frame twists (object_rigid) are per-frame se(3) like the pose corrections: same lr and decay
        motion_params = list(deformation.parameters()) if isinstance(deformation, ObjectMotion) else []
        own_group = {id(p) for p in grid_params + motion_params}
        groups = [{"params": [p for p in self.model.parameters() if id(p) not in own_group], "lr": cfg.lr, "name": "net"}]
        if grid_params:
            groups.append({"params": grid_params, "lr": cfg.grid_lr, "name": "grid", "row_sparse": True})
        if motion_params:
            groups.append({"params": motion_params, "lr": cfg.pose_lr, "name": "motion", "decay": cfg.pose_decay})
        if self.poses is not None:
            groups.append({"params": list(self.poses.parameters()), "lr": cfg.pose_lr, "name": "pose", "decay": cfg.pose_decay})
        self.optimizer = RowSparseAdam(groups, betas=(0.9, 0.99), eps=1e-15)
        self.base_lrs = [g["lr"] for g in groups]
        train_labels = scene.labels[scene.train_ids].numpy()
        start_end = {} if self.variant.guided_sampling else {"start": None, "end": None}
        eligible = sphere_footprint(scene.K, scene.c2w[scene.train_ids], scene.hw)
        if cfg.forearm == "unknown" and scene.forearm is not None:  # what the forearm hides is not background
            eligible &= ~scene.forearm[scene.train_ids].numpy()
        pool = None
        if self.variant.guided_sampling and cfg.background_band > 0:
            pool = silhouette_band(train_labels, cfg.background_band * min(scene.hw))
        # the pose polish: pose_polish Levenberg–Marquardt rounds after the joint iterations, one trainer iteration each
        if cfg.pose_polish < 0 or cfg.pose_polish_rays < 1:
            raise ValueError(f"neus.pose_polish must be >= 0 (rounds) and neus.pose_polish_rays >= 1, got {cfg.pose_polish} "
                             f"and {cfg.pose_polish_rays}")
        self.polish_iterations = cfg.pose_polish if self.poses is not None else 0
        self.total_iterations = cfg.iterations + self.polish_iterations
        self.pose_polish = None
        if self.polish_iterations:
            self.pose_polish = PosePolish(scene, cfg.pose_polish_rays, self.polish_iterations, cfg.seed, eligible=eligible)
        self.sampler = GuidedRaySampler(train_labels, cfg.iterations, seed=cfg.seed, eligible=eligible, background_pool=pool, **start_end)
        self.iteration = 0
        self.totals = new_totals()
        self.fingerprint = training_fingerprint(cfg, scene)
        self.c2w = scene.c2w.to(self.device)
        self.K = scene.K.to(self.device)
        self._train_ids = torch.from_numpy(scene.train_ids).to(self.device)
        self._set_s_floor()

    # ----------------------------------------------------------------- schedules
    def progress(self) -> float:
        """Fraction of the joint iterations done (the scene's schedules; 1 in the pose polish)."""
        return min(self.iteration / max(self.cfg.iterations, 1), 1.0)

    def polishing(self) -> bool:
        """In the pose polish: the ``neus.pose_polish`` rounds after the joint iterations, in which the scene is
        frozen and only the pose corrections move. Trained jointly, the scene takes up part of each frame's pose
        error and the corrections stall (docs/results/neus.md, camera step); against the frozen scene they go on
        converging."""
        return self.iteration >= self.cfg.iterations

    def _set_schedules(self) -> float:
        """Learning-rate warm-up + cosine decay; coarse-to-fine annealing; returns the cos-anneal ratio."""
        p, warm = self.progress(), self.cfg.warmup
        factor = p / warm if p < warm else 0.5 * (1 + math.cos(math.pi * (p - warm) / (1 - warm))) * 0.95 + 0.05
        for group, lr in zip(self.optimizer.param_groups, self.base_lrs):
            group["lr"] = 0.0 if group["name"] == "pose" and p < self.cfg.pose_start else lr * factor
            group["decay"] = self.cfg.pose_decay if group["name"] in ("pose", "motion") else 0.0  # the config's, not a checkpoint's
        # BARF: with pose refinement, encodings go coarse-to-fine (all bands/levels on at half of training)
        self.model.field.set_progress(p if self.poses is not None else None, self.cfg.coarse_to_fine)
        if self.model.deformation is not None and self.cfg.deformation_anneal:
            self.model.deformation.set_progress(p)
        self._set_s_floor()
        return min(1.0, p / self.cfg.cos_anneal) if self.cfg.cos_anneal > 0 else 1.0

    def _set_s_floor(self) -> None:
        cfg = self.cfg
        self.model.s_floor = s_floor(self.progress(), math.exp(10.0 * cfg.variance_init), cfg.s_end, cfg.s_until)

    # ----------------------------------------------------------------- rays
    def cameras(self, frame_ids: torch.Tensor) -> torch.Tensor:
        c2w = self.c2w[frame_ids]
        return c2w if self.poses is None else self.poses(frame_ids, c2w)

    def _batch(self):
        H, W = self.scene.hw
        class_weights = self.sampler.class_weights()
        flat = self.sampler.sample(self.cfg.batch_rays)
        local, pix = flat // (H * W), flat % (H * W)
        frame = torch.from_numpy(self.scene.train_ids)[local]
        v, u = pix // W, pix % W
        rgb = self.scene.images[frame, v, u].float() / 255.0
        label = self.scene.labels[frame, v, u].long()
        frame, u, v = frame.to(self.device), u.to(self.device), v.to(self.device)
        rays_o, rays_d = pixel_rays(self.K, self.cameras(frame), u, v)
        return rays_o, rays_d, frame, rgb.to(self.device), label.to(self.device), class_weights[label].to(self.device)

    # ----------------------------------------------------------------- training
    def _tabulate_gate(self) -> None:
        """Re-tabulate the object motion's gate (:meth:`NeuSRenderer.tabulate_gate`) from the current semantic head
        every ``neus.gate_every`` iterations and at the end of the joint iterations (the scene the pose polish,
        the renders and the mesh use)."""
        deformation = self.model.deformation
        if deformation is None or not deformation.gated or not self.cfg.gate_resolution:
            return
        at_step = not self.polishing() and self.iteration % self.cfg.gate_every == 0  # the polish's scene is frozen
        if at_step or self.iteration == self.cfg.iterations:
            self.model.tabulate_gate()

    def step(self) -> dict[str, float]:
        """One optimisation step; returns the loss terms."""
        self.model.train()
        cos_ratio = self._set_schedules()
        self._tabulate_gate()
        rays_o, rays_d, frame, rgb, label, ray_weight = self._batch()
        out = self.model(rays_o, rays_d, frame, cos_anneal_ratio=cos_ratio, perturb=True,
                         divergence_points=2048 if self.variant.deformation else 0)
        mask = (label > 0).float()[:, None]
        cfg = self.cfg
        silhouette_weight = None if cfg.guided_weighting == "none" else ray_weight
        colour_weight = mask if cfg.guided_weighting != "all" else mask * ray_weight[:, None]
        terms = {
            "color": losses.masked_l1(out["rgb"], rgb, colour_weight),
            "mask": losses.mask_bce(out["opacity"], mask, silhouette_weight),
            "eikonal": losses.eikonal(out["gradients"], out["inside"]),
            "semantic": losses.semantic_focal(out["semantic"], label, ray_weight=silhouette_weight),
        }
        loss = terms["color"] + cfg.weight_mask * terms["mask"] + cfg.weight_eikonal * terms["eikonal"] + cfg.weight_semantic * terms["semantic"]
        if "divergence" in out:
            terms["deformation"] = losses.divergence_loss(out["divergence"], out["divergence_weights"])
            loss = loss + cfg.weight_deformation * terms["deformation"]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        if cfg.fix_gauge:
            self._fix_gauge()
        stats = {k: float(v.detach()) for k, v in terms.items()}
        stats["loss"] = float(loss.detach())  # the step's one host sync; the check below reuses it
        if not math.isfinite(stats["loss"]):  # raised before train() can save the poisoned model
            bad = ", ".join(f"{k} {v:.4g}" for k, v in stats.items())
            raise FloatingPointError(f"NeuS {self.variant_name}: non-finite loss at iteration {self.iteration} ({bad}); checkpoints "
                                     f"in {self.out_dir} are saved every {cfg.checkpoint_every} iterations")
        self.iteration += 1
        stats["psnr"] = psnr(out["rgb"][mask[:, 0] > 0], rgb[mask[:, 0] > 0]) if mask.sum() > 0 else float("nan")
        stats["s"] = float(self.model.inv_s().detach())
        stats["kept"] = out["kept"] / max(out["weights"].numel(), 1)  # fraction of samples rendered with gradients
        sums = self.totals["loss_sums"]
        for k in LOSS_TERMS:
            if k in stats:
                sums[k] = sums.get(k, 0.0) + stats[k]
        self.totals["steps"] += 1
        self.totals["last"] = {**self.totals["last"], **stats}
        return stats

    def polish_step(self) -> dict[str, float]:
        """One pose-polish round (:mod:`hhor.neus.pose_polish`) against the frozen scene, which is rendered as in
        training at the end of its schedules, without sample jitter; returns the fraction of frames whose step was
        kept and the robust cost per ray before the round."""
        self.model.train()  # as trained: the normals' dependence on the points is part of the pose Jacobian
        self.model.requires_grad_(False)
        cos_ratio = self._set_schedules()
        self._tabulate_gate()

        def render(frame, u, v, twists):
            rays_o, rays_d = pixel_rays(self.K, self.c2w[frame] @ se3_exp(twists), u, v)
            out = self.model(rays_o, rays_d, frame, cos_anneal_ratio=cos_ratio, perturb=False)
            return torch.cat([out["rgb"], out["opacity"]], -1)

        try:
            stats = self.pose_polish.round(render, self.poses.xi.data, self.iteration - self.cfg.iterations)
        finally:
            self.model.requires_grad_(True)
        self.iteration += 1
        stats = {"polish_kept": stats["kept"], "polish_cost": stats["cost"]}
        self.totals["last"] = {**self.totals["last"], **stats}
        return stats

    def _fix_gauge(self) -> None:
        """Keep the reconstruction in the cameras' frame: the images cannot see a world motion common to all pose
        corrections, nor a motion common to all the object's per-frame motions (it moves the canonical object), so
        both are projected out of the trained frames' parameters."""
        ids = self._train_ids
        if self.poses is not None:
            self.poses.remove_common_motion(self.c2w, ids)
        if isinstance(self.model.deformation, ObjectMotion):
            self.model.deformation.remove_mean_motion(ids)

    def train(self, iterations: int | None = None, progress_bar: bool = True) -> dict:
        """Train up to ``iterations`` (default: all, the pose polish's included), saving into ``out_dir/resume.pt``, and
        resuming (:meth:`_resume`) when this trainer has not trained yet (a trainer called again goes on from its own
        state, not a reload of its save). Returns :meth:`summary`: the totals of the whole training, also of the
        segments before a resume."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.iteration == 0:
            self._resume()
        ckpt = self.out_dir / RESUME_FILE
        target = self.total_iterations if iterations is None else iterations
        start, stats = self.iteration, {}
        mark, counted = time.perf_counter(), self.iteration  # from here, time and iterations not yet in the totals
        # into a log file (not a terminal) a line every 30 s instead of a redraw per iteration
        interactive = sys.stderr.isatty()
        bar = tqdm(total=target, initial=start, desc=f"neus {self.variant_name}", unit="it", disable=not progress_bar,
                   mininterval=0.1 if interactive else 30.0, miniters=None if interactive else 1, ascii=not interactive)
        while self.iteration < target:
            if self.polishing():  # a round takes about as long as a few hundred steps: saved after each
                stats = {**stats, **self.polish_step()}
                bar.set_postfix(polish_cost=f"{stats['polish_cost']:.4f}", kept=f"{stats['polish_kept']:.2f}", refresh=False)
            else:
                stats = self.step()
                bar.set_postfix(loss=f"{stats['loss']:.4f}", psnr=f"{stats['psnr']:.2f}", refresh=False)  # drawn at update's pace
            bar.update(1)
            if self.iteration % self.cfg.checkpoint_every == 0 or self.iteration == target or self.polishing():
                now = time.perf_counter()  # the totals saved cover the training up to this save
                self.totals["seconds"] += now - mark
                self.totals["timed_iterations"] += self.iteration - counted
                mark, counted = now, self.iteration
                self.save(ckpt)
        bar.close()  # the target iteration was saved: the totals cover all but that last save
        return self.summary()

    def summary(self) -> dict:
        """The totals of the training so far: ``iterations`` (the iteration reached), ``seconds`` of training and
        ``it_per_s`` over all its segments, ``resumed_at`` (iterations it went on from a saved state at),
        ``mean_losses`` (each loss term's mean over the joint iterations), and the latest step's figures (``loss``,
        ``psnr``, ``s``, ..., the pose polish's ``polish_cost``, ``polish_kept``)."""
        t = self.totals
        return {**t["last"], "iterations": self.iteration, "seconds": t["seconds"],
                "it_per_s": t["timed_iterations"] / t["seconds"] if t["seconds"] > 0 else None,
                "resumed_at": list(t["resumed_at"]), "mean_losses": {k: v / t["steps"] for k, v in t["loss_sums"].items()}}

    def _resume(self) -> None:
        """Load the newest saved state of this training: ``resume.pt`` (unfinished) if it matches this trainer's
        :func:`training_fingerprint` (else it is stale: deleted, with a note on stderr), then ``checkpoint.pt``
        (finished; a mismatch raises). Checkpoints from before the fingerprint load unchecked."""
        current = self.fingerprint
        partial, final = self.out_dir / RESUME_FILE, self.out_dir / CHECKPOINT_FILE
        if partial.is_file():
            state = torch.load(partial, map_location=self.device, weights_only=False)
            differences = fingerprint_differences(state["fingerprint"], current)
            if not differences:
                self.load_state(state, partial)
                self._note_resume(partial)
                return
            print(f"NeuS {self.variant_name}: {partial} was trained with other settings ({'; '.join(differences)}): "
                  f"deleted, training afresh", file=sys.stderr)
            partial.unlink()
        if final.is_file():
            state = torch.load(final, map_location=self.device, weights_only=False)
            differences = fingerprint_differences(state["fingerprint"], current) if "fingerprint" in state else []
            if differences:
                raise ValueError(f"checkpoint {final} was trained with other settings ({'; '.join(differences)}): delete it "
                                 f"to train afresh, or set them back")
            self.load_state(state, final)
            self._note_resume(final)

    def _note_resume(self, path: Path) -> None:
        """Say on stderr (the stage's log) where a training goes on from, and count it in the totals."""
        print(f"NeuS {self.variant_name}: resumed at iteration {self.iteration} of {self.total_iterations} from {path}",
              file=sys.stderr)
        self.totals["resumed_at"].append(self.iteration)

    # ----------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """The whole resumable state (``resume.pt``); :func:`~hhor.neus.checkpoint.compact_state` makes the finished
        ``checkpoint.pt`` of it."""
        return {"model": self.model.state_dict(), "poses": None if self.poses is None else self.poses.state_dict(),
                "optimizer": self.optimizer.state_dict(), "sampler": self.sampler.state_dict(), "iteration": self.iteration,
                "variant": self.variant_name, "backend": self.cfg.backend, "scale_mat": self.scene.scale_mat,
                "grid_resolution": self.cfg.grid_resolution, "deformation_model": self.cfg.deformation_model,
                "pose_polish": None if self.pose_polish is None else self.pose_polish.state_dict(),
                "gate_volume": self.model.gate_volume, "fingerprint": self.fingerprint, "config": asdict(self.cfg),
                "totals": self.totals, "torch_rng": torch.get_rng_state(),
                "cuda_rng": torch.cuda.get_rng_state(self.device) if self.device.type == "cuda" else None}

    def save(self, path: str | Path) -> None:
        """Atomic write of the resumable :meth:`state_dict` (temporary file, then rename)."""
        save_atomic(self.state_dict(), path)

    def save_checkpoint(self, path: str | Path) -> None:
        """Atomic write of the compact finished-training checkpoint (:func:`~hhor.neus.checkpoint.compact_state`)."""
        save_atomic(compact_state(self.state_dict()), path)

    def load(self, path: str | Path) -> None:
        self.load_state(torch.load(path, map_location=self.device, weights_only=False), path)

    def load_state(self, state: dict, path: str | Path) -> None:
        """Restore a :meth:`state_dict` read from ``path`` (named in the errors)."""
        if state["variant"] != self.variant_name or state["backend"] != self.cfg.backend:
            raise ValueError(f"checkpoint {path} is of variant {state['variant']}/{state['backend']}, not {self.variant_name}/{self.cfg.backend}")
        resolution = state.get("grid_resolution", 128)  # checkpoints from before the setting: the fixed 128
        if self.cfg.backend == "grid" and resolution != self.cfg.grid_resolution:
            raise ValueError(f"checkpoint {path} has a grid of resolution {resolution}, the config says neus.grid_resolution "
                             f"{self.cfg.grid_resolution}: delete the checkpoint to train afresh, or set it back")
        model = state.get("deformation_model", self.cfg.deformation_model)  # older checkpoints: not recorded
        if self.model.deformation is not None and model != self.cfg.deformation_model:
            raise ValueError(f"checkpoint {path} has deformation model {model!r}, the config says neus.deformation_model "
                             f"{self.cfg.deformation_model!r}: delete the checkpoint to train afresh, or set it back")
        if "optimizer" not in state and int(state["iteration"]) < self.cfg.iterations:  # compact: nothing to go on with
            raise ValueError(f"checkpoint {path} is a finished training's (no optimiser state) at iteration {state['iteration']}, "
                             f"short of neus.iterations {self.cfg.iterations}: delete it to train afresh")
        self.model.load_state_dict(state["model"])  # a compact checkpoint's float16 tables are cast to float32
        gate = state.get("gate_volume")  # tabulated by this state's semantic head (None: tabulated when first needed)
        self.model.gate_volume = gate.to(self.device) if gate is not None and self.cfg.gate_resolution == gate.shape[-1] else None
        if self.poses is not None:
            self.poses.load_state_dict(state["poses"])
        if "optimizer" in state:  # the compact checkpoint has neither: a finished training only goes on into the polish
            self.optimizer.load_state_dict(state["optimizer"])  # its learning rates and decays: set by _set_schedules
            self.sampler.load_state_dict(state["sampler"])
        if self.pose_polish is not None and state.get("pose_polish") is not None:
            self.pose_polish.load_state_dict(state["pose_polish"])
        self.iteration = int(state["iteration"])
        saved = state.get("totals")  # older states: none (the totals start at the resume)
        self.totals = {**new_totals(), **saved, "resumed_at": list(saved.get("resumed_at", []))} if saved else new_totals()
        if "torch_rng" in state:  # the sample jitter and the eikonal and divergence subsets draw on it: a resumed run
            torch.set_rng_state(state["torch_rng"].cpu())  # goes on with the draws of an uninterrupted one
        if state.get("cuda_rng") is not None and self.device.type == "cuda":
            torch.cuda.set_rng_state(state["cuda_rng"].cpu(), self.device)
        self._set_s_floor()

    # ----------------------------------------------------------------- outputs
    @torch.no_grad()
    def fill_untrained_frames(self) -> None:
        """Give the frames never trained on (held-out, or with an interpolated camera) the per-frame parameters of
        their time neighbours: appearance code, deformation code and pose correction, linearly interpolated between
        the nearest trained frames. The video is continuous and held-out frames sit between trained ones, so this
        is what those parameters most likely were (the mean code and a zero correction ignore the pose refinement's
        and the slip's drift). Training never reads these rows."""
        tables = [self.model.appearance.weight]
        if self.model.deformation is not None:
            tables.append(self.model.deformation.latents.weight)
        if self.poses is not None:
            tables.append(self.poses.xi)
        for table in tables:
            table.copy_(interpolate_frames(table, self.scene.train_ids))

    def refined_w2c(self) -> np.ndarray:
        """(N, 4, 4) world-to-camera in metres (hand-canonical frame), after pose refinement."""
        with torch.no_grad():
            c2w = self.c2w if self.poses is None else self.poses.refine_all(self.c2w)
        c2w = c2w.double().cpu().numpy()
        S = self.scene.scale_mat
        c2w[:, :3, 3] = c2w[:, :3, 3] * S[0, 0] + S[:3, 3]
        return np.linalg.inv(c2w)

    @torch.no_grad()
    def render_image(self, frame_id: int, scale: float, chunk: int = 1024) -> dict[str, np.ndarray]:
        """Render frame ``frame_id`` at ``scale`` × resolution: rgb (h, w, 3), opacity (h, w), semantic (h, w).
        A frame never trained on needs :meth:`fill_untrained_frames` first."""
        self.model.eval()
        H, W = self.scene.hw
        h, w = max(1, round(H * scale)), max(1, round(W * scale))
        v, u = torch.meshgrid(torch.arange(h, device=self.device), torch.arange(w, device=self.device), indexing="ij")
        u, v = ((u.reshape(-1) + 0.5) / scale - 0.5), ((v.reshape(-1) + 0.5) / scale - 0.5)
        fid = torch.full_like(u, frame_id, dtype=torch.long)
        rays_o, rays_d = pixel_rays(self.K, self.cameras(fid), u, v)
        parts = {"rgb": [], "opacity": [], "semantic": []}
        for i in range(0, len(u), chunk):
            out = self.model(rays_o[i:i + chunk], rays_d[i:i + chunk], fid[i:i + chunk], perturb=False)
            for k in parts:
                parts[k].append(out[k])
        rgb = torch.cat(parts["rgb"]).reshape(h, w, 3)
        return {"rgb": rgb.clamp(0, 1).cpu().numpy(), "opacity": torch.cat(parts["opacity"]).reshape(h, w).cpu().numpy(),
                "semantic": torch.cat(parts["semantic"]).argmax(-1).reshape(h, w).cpu().numpy()}

    def write_outputs(self, train_stats: dict) -> dict:
        """``cameras.npz``, ``holdout.jpg`` and ``metrics.json``: held-out PSNR over the object+hand pixels
        (``holdout_psnr_fg``, labels > 0) and over the object pixels (``holdout_psnr_object``, label 2), each the
        mean over held-out frames of the per-frame PSNR (frames without such pixels are left out; None if none),
        and ``train_stats`` (:meth:`train`'s totals). Held-out frames are rendered, and their cameras written, with
        :meth:`fill_untrained_frames`. Then, last, the compact ``checkpoint.pt`` with the state these came from, and
        ``resume.pt`` goes only when all four are there. A scene without a held-out frame is refused before any is
        written (:func:`~hhor.neus.data.load_scene` holds one out whenever it can)."""
        if len(self.scene.holdout_ids) == 0:
            raise ValueError(f"NeuS {self.variant_name}: the scene has no held-out frame to render into {self.out_dir / 'holdout.jpg'}; "
                             f"{self.out_dir / RESUME_FILE} is kept")
        self._tabulate_gate()  # after the last step: the final scene's gate, for these renders and the mesh
        self.fill_untrained_frames()
        np.savez(self.out_dir / "cameras.npz", K=self.scene.K.numpy().astype(np.float64), w2c=self.refined_w2c(),
                 observed=self.scene.observed)
        tiles, names, psnrs, psnrs_obj = [], [], [], []
        for fid in self.scene.holdout_ids:
            r = self.render_image(int(fid), self.cfg.render_scale)
            h, w = r["opacity"].shape
            gt = cv2.resize(self.scene.images[fid].numpy(), (w, h), interpolation=cv2.INTER_AREA)
            gt_labels = cv2.resize(self.scene.labels[fid].numpy(), (w, h), interpolation=cv2.INTER_NEAREST)
            fg = gt_labels > 0
            pred = (r["rgb"] * 255).astype(np.uint8)
            if fg.any():
                psnrs.append(psnr(torch.from_numpy(r["rgb"][fg]), torch.from_numpy(gt[fg] / 255.0)))
            obj = gt_labels == OBJECT
            if obj.any():
                psnrs_obj.append(psnr(torch.from_numpy(r["rgb"][obj]), torch.from_numpy(gt[obj] / 255.0)))
            tiles += [gt, np.where(fg[..., None], pred, 0).astype(np.uint8), (np.stack([r["opacity"]] * 3, -1) * 255).astype(np.uint8)]
            names += [f"input {fid}", "render (masked)", "opacity"]
        write_image(self.out_dir / "holdout.jpg", image_grid(tiles, names, columns=3))
        metrics = {"variant": self.variant_name, "backend": self.cfg.backend, "deformation_model": self.cfg.deformation_model
                   if self.variant.deformation else None, "holdout_psnr_fg": float(np.mean(psnrs)) if psnrs else None,
                   "holdout_psnr_object": float(np.mean(psnrs_obj)) if psnrs_obj else None,
                   "holdout_ids": self.scene.holdout_ids.tolist(), "train_frames": len(self.scene.train_ids), **train_stats}
        (self.out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
        self.save_checkpoint(self.out_dir / CHECKPOINT_FILE)
        missing = [name for name in OUTPUTS if not (self.out_dir / name).is_file()]
        if missing:  # resume.pt stays: the rerun writes the outputs again without training
            raise RuntimeError(f"NeuS {self.variant_name}: {', '.join(missing)} not written in {self.out_dir}; "
                               f"{self.out_dir / RESUME_FILE} is kept")
        (self.out_dir / RESUME_FILE).unlink(missing_ok=True)
        return metrics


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
