"""NeuS training loop: the :class:`Trainer`, its steps and pose-polish rounds, and how it saves and resumes itself.

What is trained is the variant's (:mod:`hhor.neus.variants`): the renderer
(:func:`~hhor.neus.renderer.make_renderer`), the pose corrections, the optimiser
(:func:`~hhor.neus.optim.make_optimizer`). The schedules are :mod:`hhor.neus.schedules`, the loss
:func:`~hhor.neus.losses.training_loss` (with its per-ray weights of guided sampling), the rays
:func:`~hhor.neus.sampler.training_sampler`'s (guided: background rays from a band around the silhouette). With pose
refinement, ``neus.pose_polish`` adds rounds after the joint iterations that refine the pose corrections alone
against the frozen scene, by Levenberg–Marquardt (:mod:`hhor.neus.pose_polish`, :meth:`Trainer.polish_step`).
The training saves itself into ``resume.pt`` every ``checkpoint_every`` iterations and goes on from it, or from a
finished ``checkpoint.pt``, when it starts (:mod:`hhor.neus.checkpoint`); :meth:`Trainer.write_outputs` writes the
outputs (:mod:`hhor.neus.outputs`). Trainers of a scene on disk, or restored from a checkpoint: :mod:`hhor.neus.stage`.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from hhor.config import NeusConfig
from hhor.neus import outputs, schedules
from hhor.neus.checkpoint import RESUME_FILE, check_state, compact_state, resume_state, save_atomic, training_fingerprint
from hhor.neus.data import Scene, pixel_rays, training_pixels
from hhor.neus.deformation import ObjectMotion
from hhor.neus.device import pick_device
from hhor.neus.losses import training_loss
from hhor.neus.optim import make_optimizer
from hhor.neus.pose_polish import PosePolish
from hhor.neus.poses import PoseRefinement
from hhor.neus.renderer import make_renderer
from hhor.neus.sampler import training_sampler
from hhor.neus.variants import VARIANTS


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
        self.model = make_renderer(cfg, n, cfg.deformation_model if self.variant.deformation else None).to(self.device)
        if cfg.gate_every < 1:
            raise ValueError(f"neus.gate_every must be >= 1 (iterations between tabulations of the gate), got {cfg.gate_every}")
        self.poses = PoseRefinement(n).to(self.device) if self.variant.pose_refinement else None
        self.optimizer = make_optimizer(self.model, self.poses, cfg)
        self.base_lrs = [g["lr"] for g in self.optimizer.param_groups]
        eligible = training_pixels(scene, forearm_unknown=cfg.forearm == "unknown")
        # the pose polish: pose_polish Levenberg–Marquardt rounds after the joint iterations, one trainer iteration each
        if cfg.pose_polish < 0 or cfg.pose_polish_rays < 1:
            raise ValueError(f"neus.pose_polish must be >= 0 (rounds) and neus.pose_polish_rays >= 1, got {cfg.pose_polish} "
                             f"and {cfg.pose_polish_rays}")
        self.polish_iterations = cfg.pose_polish if self.poses is not None else 0
        self.total_iterations = cfg.iterations + self.polish_iterations
        self.pose_polish = None
        if self.polish_iterations:
            self.pose_polish = PosePolish(scene, cfg.pose_polish_rays, self.polish_iterations, cfg.seed, eligible=eligible)
        self.sampler = training_sampler(scene.labels[scene.train_ids].numpy(), cfg.iterations, cfg.seed, eligible,
                                        self.variant.guided_sampling, cfg.background_band * min(scene.hw))
        self.iteration = 0
        self.totals = outputs.new_totals()
        self.fingerprint = training_fingerprint(cfg, scene)
        self.c2w = scene.c2w.to(self.device)
        self.K = scene.K.to(self.device)
        self._train_ids = torch.from_numpy(scene.train_ids).to(self.device)
        self._set_s_floor()

    # ----------------------------------------------------------------- schedules
    def progress(self) -> float:
        """Fraction of the joint iterations done (the scene's schedules; 1 in the pose polish)."""
        return schedules.progress(self.iteration, self.cfg.iterations)

    def polishing(self) -> bool:
        """In the pose polish: the ``neus.pose_polish`` rounds after the joint iterations, in which the scene is
        frozen and only the pose corrections move. Trained jointly, the scene takes up part of each frame's pose
        error and the corrections stall (docs/results/neus.md, camera step); against the frozen scene they go on
        converging."""
        return self.iteration >= self.cfg.iterations

    def _set_schedules(self) -> float:
        """Set this iteration's learning rates, decays, coarse-to-fine annealing and s floor
        (:mod:`hhor.neus.schedules`); returns the cos-anneal ratio."""
        cfg, p = self.cfg, self.progress()
        factor, pose_on = schedules.lr_factor(p, cfg.warmup), schedules.pose_lr_on(p, cfg.pose_start)
        for group, lr in zip(self.optimizer.param_groups, self.base_lrs):
            group["lr"] = 0.0 if group["name"] == "pose" and not pose_on else lr * factor
            group["decay"] = cfg.pose_decay if group["name"] in ("pose", "motion") else 0.0  # the config's, not a checkpoint's
        self.model.field.set_progress(schedules.coarse_to_fine_progress(p, self.poses is not None), cfg.coarse_to_fine)
        if self.model.deformation is not None and cfg.deformation_anneal:
            self.model.deformation.set_progress(p)
        self._set_s_floor()
        return schedules.cos_anneal_ratio(p, cfg.cos_anneal)

    def _set_s_floor(self) -> None:
        cfg = self.cfg
        self.model.s_floor = schedules.s_floor(self.progress(), math.exp(10.0 * cfg.variance_init), cfg.s_end, cfg.s_until)

    def _tabulate_gate(self) -> None:
        """Re-tabulate the object motion's gate (:meth:`NeuSRenderer.tabulate_gate`) from the current semantic head
        when :func:`~hhor.neus.schedules.gate_due` (the end of the joint iterations included: the scene the pose
        polish, the renders and the mesh use)."""
        deformation = self.model.deformation
        if deformation is None or not deformation.gated or not self.cfg.gate_resolution:
            return
        if schedules.gate_due(self.iteration, self.cfg.iterations, self.cfg.gate_every):
            self.model.tabulate_gate()

    # ----------------------------------------------------------------- steps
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

    def step(self) -> dict[str, float]:
        """One optimisation step; returns the loss terms."""
        self.model.train()
        cos_ratio = self._set_schedules()
        self._tabulate_gate()
        rays_o, rays_d, frame, rgb, label, ray_weight = self._batch()
        out = self.model(rays_o, rays_d, frame, cos_anneal_ratio=cos_ratio, perturb=True,
                         divergence_points=2048 if self.variant.deformation else 0)
        loss, terms = training_loss(out, rgb, label, ray_weight, self.cfg)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        if self.cfg.fix_gauge:
            self._fix_gauge()
        stats = {k: float(v.detach()) for k, v in terms.items()}
        stats["loss"] = float(loss.detach())  # the step's one host sync; the check below reuses it
        if not math.isfinite(stats["loss"]):  # raised before train() can save the poisoned model
            bad = ", ".join(f"{k} {v:.4g}" for k, v in stats.items())
            raise FloatingPointError(f"NeuS {self.variant_name}: non-finite loss at iteration {self.iteration} ({bad}); checkpoints "
                                     f"in {self.out_dir} are saved every {self.cfg.checkpoint_every} iterations")
        self.iteration += 1
        fg = label > 0
        stats["psnr"] = outputs.psnr(out["rgb"][fg], rgb[fg]) if fg.sum() > 0 else float("nan")
        stats["s"] = float(self.model.inv_s().detach())
        stats["kept"] = out["kept"] / max(out["weights"].numel(), 1)  # fraction of samples rendered with gradients
        outputs.count_step(self.totals, stats)
        return stats

    def polish_step(self) -> dict[str, float]:
        """One pose-polish round (:mod:`hhor.neus.pose_polish`) against the frozen scene, which is rendered as in
        training at the end of its schedules, without sample jitter; returns the fraction of frames whose step was
        kept and the robust cost per ray before the round."""
        self.model.train()  # as trained: the normals' dependence on the points is part of the pose Jacobian
        cos_ratio = self._set_schedules()
        self._tabulate_gate()
        stats = self.pose_polish.round_against(self.model, self.K, self.c2w, self.poses.xi.data, self.iteration - self.cfg.iterations,
                                               cos_ratio)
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
        """The totals of the training so far (:func:`~hhor.neus.outputs.summary`)."""
        return outputs.summary(self.totals, self.iteration)

    # ----------------------------------------------------------------- state
    def _resume(self) -> None:
        """Go on from the newest saved state of this training (:func:`~hhor.neus.checkpoint.resume_state`), if any,
        saying so on stderr (the stage's log) and counting it in the totals."""
        found = resume_state(self.out_dir, self.fingerprint, self.device, f"NeuS {self.variant_name}")
        if found is None:
            return
        state, path = found
        self.load_state(state, path)
        print(f"NeuS {self.variant_name}: resumed at iteration {self.iteration} of {self.total_iterations} from {path}",
              file=sys.stderr)
        self.totals["resumed_at"].append(self.iteration)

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
        """Restore a :meth:`state_dict` read from ``path`` (named in the errors: :func:`~hhor.neus.checkpoint.check_state`)."""
        check_state(state, path, self.variant_name, self.cfg, self.model.deformation is not None)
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
        self.totals = {**outputs.new_totals(), **saved, "resumed_at": list(saved.get("resumed_at", []))} if saved else outputs.new_totals()
        if "torch_rng" in state:  # the sample jitter and the eikonal and divergence subsets draw on it: a resumed run
            torch.set_rng_state(state["torch_rng"].cpu())  # goes on with the draws of an uninterrupted one
        if state.get("cuda_rng") is not None and self.device.type == "cuda":
            torch.cuda.set_rng_state(state["cuda_rng"].cpu(), self.device)
        self._set_s_floor()

    # ----------------------------------------------------------------- outputs
    def refined_w2c(self) -> np.ndarray:
        """(N, 4, 4) world-to-camera in metres (hand-canonical frame), after pose refinement."""
        return outputs.refined_w2c(self.c2w, self.poses, self.scene.scale_mat)

    def render_image(self, frame_id: int, scale: float, chunk: int = 1024) -> dict[str, np.ndarray]:
        """Render frame ``frame_id`` at ``scale`` × resolution (:func:`~hhor.neus.outputs.render_image`). A frame
        never trained on needs :func:`~hhor.neus.outputs.fill_untrained_frames` first."""
        return outputs.render_image(self.model, self.K, self.cameras, self.scene.hw, frame_id, scale, chunk)

    def write_outputs(self, train_stats: dict) -> dict:
        """The outputs of the finished training (:func:`~hhor.neus.outputs.write_outputs`; ``train_stats``:
        :meth:`train`'s totals), rendered with the final scene's gate and with the per-frame parameters of the
        untrained frames filled in (:func:`~hhor.neus.outputs.fill_untrained_frames`). A scene without a held-out
        frame is refused before any is written (:func:`~hhor.neus.data.load_scene` holds one out whenever it can)."""
        if len(self.scene.holdout_ids) == 0:
            raise ValueError(f"NeuS {self.variant_name}: the scene has no held-out frame to render into {self.out_dir / 'holdout.jpg'}; "
                             f"{self.out_dir / RESUME_FILE} is kept")
        self._tabulate_gate()  # after the last step: the final scene's gate, for these renders and the mesh
        outputs.fill_untrained_frames(self.model, self.poses, self.scene.train_ids)
        head = {"variant": self.variant_name, "backend": self.cfg.backend,
                "deformation_model": self.cfg.deformation_model if self.variant.deformation else None}
        return outputs.write_outputs(self.out_dir, self.scene, self.refined_w2c(), self.render_image, self.cfg.render_scale, head,
                                     train_stats, self.save_checkpoint, f"NeuS {self.variant_name}")
