"""The ``make_masks`` stage: read frames and the hand fit (or the synthetic ground truth), write the maps.

Output directory (written under a temporary name, renamed when complete)::

    labels/000000.png ...  uint8 semantic map per frame: 0 background, 1 hand, 2 object, 3 forearm (the foreground of
                           the forearm region that is neither: not the object, but it can hide it, so NeuS does not
                           take it for empty space) or unknown (an estimated background's ``bg_unknown.png`` pixels
                           that the maps do not call hand or object: not trusted to be empty space either)
    overlay.jpg            some frames with the labels blended in
    masks.json             source ("estimated" | "groundtruth"), frame count, seconds per frame

Their scores against a synthetic capture's ground truth are the scoring rule's (:func:`hhor.eval.masks.score_masks`).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from hhor.capture.groundtruth import at_frames, load_ground_truth, load_semantic_at_frames
from hhor.config import HandConfig, MasksConfig
from hhor.frames import load_background_unknown, load_frames
from hhor.hand.model import HandLayer, load_hand_model
from hhor.labels import BACKGROUND, FOREARM
from hhor.masks.semantic import make_semantic_maps
from hhor.masks.wrist import wrist_edge_vertices
from hhor.video import write_image
from hhor.viz import image_grid, overlay_labels

_FIT_KEYS = ("K", "R", "T", "vertices", "faces", "observed")


def load_fit(path: str | Path, n_frames: int) -> dict[str, np.ndarray]:
    """Arrays of a hand fit ``fit.npz`` (K, R, T, vertices, faces, observed), checked against ``n_frames``, and its
    hand ``side`` (str) where the file has one (fits written before the side was stored have none)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hand fit {path} does not exist: run fit_hand first")
    with np.load(path) as data:
        missing = [k for k in _FIT_KEYS if k not in data.files]
        if missing:
            raise ValueError(f"hand fit {path} lacks {', '.join(missing)}")
        fit = {k: data[k] for k in _FIT_KEYS}
        if "side" in data.files:
            fit["side"] = str(data["side"])
    if len(fit["R"]) != n_frames:
        raise ValueError(f"hand fit {path} has {len(fit['R'])} frames but the frame directory has {n_frames}")
    return fit


def ground_truth_hand(capture_dir: str | Path, source_indices, hand_cfg: HandConfig = HandConfig()) -> dict[str, np.ndarray]:
    """The synthetic GT hand in the layout of ``fit.npz`` (canonical vertices posed with the GT θ, β)."""
    gt = at_frames(load_ground_truth(capture_dir), source_indices, str(capture_dir))
    info = Path(capture_dir) / "gt" / "info.json"
    side = json.loads(info.read_text()).get("side", hand_cfg.render_side) if info.is_file() else hand_cfg.render_side
    model = load_hand_model(hand_cfg.model_path, side)
    with torch.no_grad():
        out = HandLayer(model).double()(torch.tensor(gt["hand_pose"])[None], torch.tensor(gt["hand_betas"])[None])
    n = len(gt["w2c"])
    return {"K": gt["K"], "R": gt["w2c"][:, :3, :3], "T": gt["w2c"][:, :3, 3], "vertices": out.vertices[0].numpy(), "faces": model.f, "observed": np.ones(n, bool), "side": side}


def make_masks(frames_dir: str | Path, out_dir: str | Path, cfg: MasksConfig = MasksConfig(), fit_path: str | Path | None = None,
               semantic: str | Path | None = None, hand_cfg: HandConfig = HandConfig()) -> dict:
    """Write the semantic maps of ``frames_dir`` into ``out_dir`` (layout in the module docstring).

    ``cfg.source`` "estimated" needs ``fit_path``; "groundtruth" (a diagnostic) copies a synthetic capture's
    ``semantic`` maps (``gt/semantic.npz``). Returns the ``masks.json`` contents.
    """
    frames_dir, out_dir = Path(frames_dir), Path(out_dir)
    frames, bg, meta = load_frames(frames_dir)
    start = time.perf_counter()
    if cfg.source == "groundtruth":
        if semantic is None:
            raise ValueError("masks.source 'groundtruth' needs a synthetic capture's gt/semantic.npz (semantic)")
        labels = load_semantic_at_frames(semantic, meta["source_indices"]).astype(np.uint8)
    else:
        if fit_path is None:
            raise ValueError("masks.source 'estimated' needs the hand fit (fit_path)")
        fit = load_fit(fit_path, len(frames))
        if "side" in fit:
            side = hand_cfg.resolve(fit["side"], str(fit_path))  # auto: the side the fit used
        elif hand_cfg.side == "auto":
            raise ValueError(f"hand fit {fit_path} does not say which hand it holds (written before fit.npz stored it): run fit_hand again, or set hand.side")
        else:
            side = hand_cfg.side
        model = load_hand_model(hand_cfg.model_path, side)
        if len(fit["vertices"]) != len(model.v_template):
            raise ValueError(f"hand fit {fit_path} has {len(fit['vertices'])} vertices, the hand model {len(model.v_template)}")
        maps = make_semantic_maps(
            frames, bg, fit["K"], fit["R"], fit["T"], fit["vertices"], fit["faces"], wrist_edge_vertices(model), cfg,
            fit["observed"], frames_name=str(frames_dir / "images"), bg_name=str(frames_dir / "bg.png"),
        )  # fmt: skip
        labels = np.where((maps.labels == BACKGROUND) & maps.foreground & maps.forearm, FOREARM, maps.labels).astype(np.uint8)
        unknown = load_background_unknown(frames_dir)
        if unknown is not None:
            # An estimated background is not known there (hidden or changing in most frames): what the foreground
            # and colour model did not take for hand or object is not trusted background either, but label 3,
            # which NeuS never takes for empty space (neus.forearm).
            labels[(labels == BACKGROUND) & unknown[None]] = FOREARM
    seconds = (time.perf_counter() - start) / len(frames)

    tmp = out_dir.with_name(out_dir.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "labels").mkdir(parents=True)
    for i, lab in enumerate(labels):
        write_image(tmp / "labels" / f"{i:06d}.png", lab)
    pick = np.linspace(0, len(frames) - 1, min(8, len(frames))).round().astype(int)
    sheet = image_grid([overlay_labels(frames[i], labels[i]) for i in pick], [f"frame {meta['source_indices'][i]}" for i in pick])
    write_image(tmp / "overlay.jpg", sheet)
    info = {"source": cfg.source, "frames": len(frames), "seconds_per_frame": seconds, "labels": {"0": "background", "1": "hand", "2": "object", "3": "forearm (or unknown background)"}}
    (tmp / "masks.json").write_text(json.dumps(info, indent=1))
    shutil.rmtree(out_dir, ignore_errors=True)
    tmp.rename(out_dir)
    return info


def load_labels(masks_dir: str | Path) -> np.ndarray:
    """Read the semantic maps (N, H, W) uint8 of a ``make_masks`` output directory."""
    files = sorted((Path(masks_dir) / "labels").glob("*.png"))
    if not files:
        raise FileNotFoundError(f"{masks_dir}/labels holds no maps: run make_masks first")
    return np.stack([cv2.imread(str(f), cv2.IMREAD_UNCHANGED) for f in files])
