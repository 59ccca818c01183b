"""Saved NeuS trainings: the training fingerprint, the two files a training leaves, which of them a training goes on
from (:func:`resume_state`, :func:`check_state`), and :func:`load_model`.

``resume.pt`` (:data:`RESUME_FILE`) is the whole resumable state of an unfinished training (model, pose corrections,
optimiser moments, sampler and pose-polish state, RNG states, the running totals of time and losses); the trainer
(:mod:`hhor.neus.trainer`) writes it every ``neus.checkpoint_every`` iterations and at the end. It is not a rule
output: Snakemake deletes a job's outputs before it runs the job again, so a killed ``train_neus`` job resumes where
it stopped only from a file it does not know of. Writing the outputs (:func:`hhor.neus.outputs.write_outputs`)
turns it into ``checkpoint.pt`` and deletes it only once every output is written, so a job that fails there reruns
them without training again. Both files record the settings that shape the training and a digest of the scene
(:func:`training_fingerprint`). A ``resume.pt`` of other settings or another scene is stale (the job reruns because
they changed) and is dropped, so the training starts afresh; a finished ``checkpoint.pt`` of other settings is an
error, not a result to reuse (:func:`resume_state`).

``checkpoint.pt`` (:data:`CHECKPOINT_FILE`) is the finished training, compact (:func:`compact_state`): what mesh
extraction, renders and evaluation need — model weights, pose corrections (+ deformation codes and appearance
codes, which are model weights), the tabulated gate, the pose polish's damping, the scene normalisation, the
config and the fingerprint, the iteration and the totals — without the optimiser's moments (two more copies of
every weight), the sampler or the RNG states. The big feature tables of the grid backend (:data:`HALF_PRECISION`)
are stored as float16 (loading casts them back to float32): the mesh it gives stays within a few per cent of a
lattice cell of the float32 one (sizes and differences: docs/results/speed.md, the compact checkpoint).
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch

from hhor.config import NeusConfig
from hhor.neus.data import Scene
from hhor.neus.poses import PoseRefinement
from hhor.neus.renderer import NeuSRenderer, make_renderer
from hhor.neus.schedules import progress, s_floor

RESUME_FILE = "resume.pt"  # the state of an unfinished training, beside the outputs (module doc)
CHECKPOINT_FILE = "checkpoint.pt"  # the finished training, compact

# settings that do not change what the training computes: how often it is saved, how it is rendered, meshed and
# run, and the pose polish, which runs after the joint iterations (a finished training may go on into it)
NOT_TRAINING = frozenset({"checkpoint_every", "render_scale", "mesh_resolution", "mesh_labels", "device", "pose_polish",
                          "pose_polish_rays"})

# model-state entries (name suffixes) stored as float16 in the compact checkpoint: the grid backend's feature tables
HALF_PRECISION = ("grid.table",)

# what the resumable state has and the compact checkpoint leaves out
RESUME_ONLY = ("optimizer", "sampler", "torch_rng", "cuda_rng")


def training_fingerprint(cfg: NeusConfig, scene: Scene) -> dict:
    """What a saved training was trained with: ``settings`` (the ``neus`` config without :data:`NOT_TRAINING`) and
    ``scene``, a BLAKE2 digest of the scene's images, labels, forearm pixels, cameras, normalisation and frame split."""
    digest = hashlib.blake2b(digest_size=16)
    forearm = () if scene.forearm is None else (scene.forearm,)
    for array in (scene.images, scene.labels, *forearm, scene.K, scene.c2w, scene.scale_mat, scene.train_ids, scene.holdout_ids):
        array = array.numpy() if isinstance(array, torch.Tensor) else np.asarray(array)
        digest.update(str((array.dtype, array.shape)).encode())
        digest.update(np.ascontiguousarray(array).tobytes())
    return {"settings": {k: v for k, v in asdict(cfg).items() if k not in NOT_TRAINING}, "scene": digest.hexdigest()}


def fingerprint_differences(saved: dict, current: dict) -> list[str]:
    """What differs between two :func:`training_fingerprint` s, one phrase each (``neus.lr 0.001 -> 0.002``)."""
    keys = sorted(set(saved["settings"]) | set(current["settings"]))
    out = [f"neus.{k} {saved['settings'].get(k, '(unset)')} -> {current['settings'].get(k, '(unset)')}" for k in keys
           if saved["settings"].get(k) != current["settings"].get(k)]
    if saved["scene"] != current["scene"]:
        out.append("the scene (frames, cameras or semantic maps)")
    return out


def compact_state(state: dict) -> dict:
    """The finished-training checkpoint of a resumable ``state`` (:meth:`Trainer.state_dict`): the same entries
    without :data:`RESUME_ONLY`, the :data:`HALF_PRECISION` tables of the model as float16 (CPU tensors), marked
    ``compact: True``."""
    model = {k: (v.detach().to("cpu", torch.float16) if k.endswith(HALF_PRECISION) and v.is_floating_point() else v.detach().cpu())
             for k, v in state["model"].items()}
    out = {k: v for k, v in state.items() if k not in RESUME_ONLY and k != "model"}
    return {**out, "model": model, "compact": True}


def save_atomic(state: dict, path: str | Path) -> None:
    """``torch.save`` into a temporary file beside ``path``, then rename (a killed job leaves no half file)."""
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def saved_config(state: dict, cfg: NeusConfig | None = None) -> NeusConfig:
    """``cfg`` (default :class:`NeusConfig`) with the settings that shaped a saved training (all but
    :data:`NOT_TRAINING`, which stay ``cfg``'s: how to render, mesh and run) set as it was trained: from its recorded
    ``config``, else its fingerprint's settings, else (files from before either) the recorded backend, grid
    resolution and deformation model. Settings this code does not know are dropped."""
    base = NeusConfig() if cfg is None else cfg
    known = {f.name for f in fields(NeusConfig)} - NOT_TRAINING
    recorded = state.get("config") or state.get("fingerprint", {}).get("settings") or {}
    settings = {k: v for k, v in recorded.items() if k in known}
    for key in ("backend", "grid_resolution", "deformation_model"):
        if key not in settings and key in state:
            settings[key] = state[key]
    return replace(base, **settings)


def resume_state(out_dir: Path, fingerprint: dict, device: torch.device, name: str) -> tuple[dict, Path] | None:
    """The newest saved state of the training of ``fingerprint`` (:func:`training_fingerprint`) in ``out_dir`` and
    its file, or None: ``resume.pt`` (unfinished) if its fingerprint matches (else it is stale: deleted, with a note
    on stderr naming the training ``name``), then ``checkpoint.pt`` (finished; a mismatch raises). Checkpoints from
    before the fingerprint are taken unchecked."""
    partial, final = out_dir / RESUME_FILE, out_dir / CHECKPOINT_FILE
    if partial.is_file():
        state = torch.load(partial, map_location=device, weights_only=False)
        differences = fingerprint_differences(state["fingerprint"], fingerprint)
        if not differences:
            return state, partial
        print(f"{name}: {partial} was trained with other settings ({'; '.join(differences)}): "
              f"deleted, training afresh", file=sys.stderr)
        partial.unlink()
    if final.is_file():
        state = torch.load(final, map_location=device, weights_only=False)
        differences = fingerprint_differences(state["fingerprint"], fingerprint) if "fingerprint" in state else []
        if differences:
            raise ValueError(f"checkpoint {final} was trained with other settings ({'; '.join(differences)}): delete it "
                             f"to train afresh, or set them back")
        return state, final
    return None


def check_state(state: dict, path: str | Path, variant: str, cfg: NeusConfig, deformation: bool) -> None:
    """Refuse a saved ``state`` (read from ``path``) that a trainer of ``variant`` with ``cfg`` (and a deformation,
    if ``deformation``) cannot go on from: another variant or backend, grid resolution or deformation model, or a
    compact checkpoint (no optimiser state) short of ``neus.iterations``."""
    if state["variant"] != variant or state["backend"] != cfg.backend:
        raise ValueError(f"checkpoint {path} is of variant {state['variant']}/{state['backend']}, not {variant}/{cfg.backend}")
    resolution = state.get("grid_resolution", 128)  # checkpoints from before the setting: the fixed 128
    if cfg.backend == "grid" and resolution != cfg.grid_resolution:
        raise ValueError(f"checkpoint {path} has a grid of resolution {resolution}, the config says neus.grid_resolution "
                         f"{cfg.grid_resolution}: delete the checkpoint to train afresh, or set it back")
    model = state.get("deformation_model", cfg.deformation_model)  # older checkpoints: not recorded
    if deformation and model != cfg.deformation_model:
        raise ValueError(f"checkpoint {path} has deformation model {model!r}, the config says neus.deformation_model "
                         f"{cfg.deformation_model!r}: delete the checkpoint to train afresh, or set it back")
    if "optimizer" not in state and int(state["iteration"]) < cfg.iterations:  # compact: nothing to go on with
        raise ValueError(f"checkpoint {path} is a finished training's (no optimiser state) at iteration {state['iteration']}, "
                         f"short of neus.iterations {cfg.iterations}: delete it to train afresh")


@dataclass
class TrainedModel:
    """A saved training restored for use (:func:`load_model`).

    Attributes:
        renderer: the :class:`NeuSRenderer` (field, sharpness, appearance codes, deformation and its gate), in eval mode.
        poses: the pose corrections (:class:`PoseRefinement`), or None for a variant without pose refinement.
        scale_mat: (4, 4) normalised -> world (metres). variant: the variant's name. iteration: iterations trained.
        config: the config it was trained with (:func:`saved_config`). totals: the training's running totals (or {}).
    """

    renderer: NeuSRenderer
    poses: PoseRefinement | None
    scale_mat: np.ndarray
    variant: str
    iteration: int
    config: NeusConfig
    totals: dict


def load_model(path: str | Path, device: torch.device | str = "cpu", cfg: NeusConfig | None = None) -> TrainedModel:
    """Restore the model of a ``checkpoint.pt`` (compact) or ``resume.pt`` on ``device``: only the renderer (field,
    deformation, appearance) and the pose corrections are built — no optimiser, sampler or scene. ``cfg`` fills the
    settings a file from before the config was recorded does not have (:func:`saved_config`)."""
    path = Path(path)
    try:
        state = torch.load(path, map_location=device, weights_only=False)
    except (OSError, RuntimeError, EOFError) as err:
        raise ValueError(f"{path} is not a readable NeuS checkpoint: {err}") from err
    if not isinstance(state, dict) or "model" not in state or "variant" not in state:
        raise ValueError(f"{path} is not a NeuS training checkpoint (no model or variant)")
    cfg = saved_config(state, cfg)
    weights = state["model"]
    n = weights["appearance.weight"].shape[0]
    deformation = state.get("deformation_model", cfg.deformation_model) if any(k.startswith("deformation.") for k in weights) else None
    renderer = make_renderer(cfg, n, deformation)
    try:
        renderer.load_state_dict(weights)  # float16 tables are cast to the parameters' float32
    except RuntimeError as err:
        raise ValueError(f"{path}: the saved model does not fit the model its config describes ({err})") from err
    renderer.to(device).eval()
    gate = state.get("gate_volume")
    renderer.gate_volume = gate.to(device, torch.float32) if gate is not None and gate.shape[-1] == cfg.gate_resolution else None
    iteration = int(state.get("iteration", 0))
    renderer.s_floor = s_floor(progress(iteration, cfg.iterations), float(np.exp(10.0 * cfg.variance_init)), cfg.s_end, cfg.s_until)
    poses = None
    if state.get("poses") is not None:
        poses = PoseRefinement(n).to(device)
        poses.load_state_dict(state["poses"])
        poses.requires_grad_(False)
    return TrainedModel(renderer, poses, np.asarray(state["scale_mat"]), state["variant"], iteration, cfg, state.get("totals", {}))
