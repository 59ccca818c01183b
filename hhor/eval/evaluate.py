"""Score one object mesh against its ground truth (rule ``evaluate``): ``metrics.json`` and a preview picture.

Metric definitions (normalisation, Chamfer, F-score, ICP, cd_hhor) are in :mod:`hhor.eval.geometry`. The JSON holds:

- ``cd``, ``cd_pct``, ``cd_mm``, ``accuracy``, ``completeness``, ``fscore_1``, ``fscore_2``, ``precision_1|2``,
  ``recall_1|2``: after normalising both meshes by the GT's bbox (centre, diagonal) and multi-start rigid ICP
  (``icp``: rotation, translation in normalised units, scale, whether scale was fitted, winning start).
  ``cd`` is in normalised units (GT bbox diagonal = 1), ``cd_pct`` = 100·cd, ``cd_mm`` = cd·D·1000.
- with ``canonical`` (synthetic captures, GT in the hand-canonical frame): the same numbers with no ICP, suffixed
  ``_canonical`` (``cd_canonical``, ``cd_canonical_pct``, ``cd_canonical_m``, ``cd_canonical_mm``, ``fscore_1_canonical`` ...).
- ``cd_hhor`` (+ ``cd_hhor_reflection``, ``cd_hhor_scale``, vertex counts): the original release's definition, for
  comparison with the paper's Table 1 only.
- ``holdout_psnr_fg`` and ``holdout_psnr_object`` copied from NeuS's ``metrics.json`` (null when absent);
  ``vertices_pred``, ``faces_pred``, ``vertices_gt``, ``faces_gt``.
With no GT mesh every geometry field is null and ``note`` says so.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from hhor.config import EvalConfig
from hhor.eval.geometry import (align_icp, apply_similarity, cd_hhor, distance_scores, icp, rotation_angle_deg, sample_points,
                                surface_distances, unit_normalisation)
from hhor.post.meshio import load_mesh, to_jsonable, write_json
from hhor.post.preview import distance_colors, views_of
from hhor.viz import image_grid

THRESHOLDS = (0.01, 0.02)  # F-score thresholds, fractions of the unit size (GT bbox diagonal)
NORMALISATION = ("x -> (x - c) / D with c the centre and D the diagonal of the GT mesh's axis-aligned bounding box, "
                 "the same map applied to both meshes (GT bbox diagonal = 1 unit)")
GEOMETRY_KEYS = ("cd", "cd_pct", "cd_mm", "accuracy", "completeness", "fscore_1", "fscore_2", "precision_1", "recall_1",
                 "precision_2", "recall_2", "icp", "gt_bbox_diagonal_m", "gt_bbox_centre_m",
                 "cd_canonical", "cd_canonical_pct", "cd_canonical_m", "cd_canonical_mm", "fscore_1_canonical", "fscore_2_canonical",
                 "precision_1_canonical", "recall_1_canonical", "precision_2_canonical", "recall_2_canonical",
                 "cd_hhor", "cd_hhor_reflection", "cd_hhor_scale", "cd_hhor_vertices_pred", "cd_hhor_vertices_gt",
                 "vertices_gt", "faces_gt")


def _scores(d_pg: np.ndarray, d_gp: np.ndarray, diag: float, suffix: str = "") -> dict:
    """Chamfer/F-score dict of the normalised distances (:func:`hhor.eval.geometry.distance_scores`) with the key names
    of the JSON (``suffix`` e.g. ``_canonical``)."""
    cf = distance_scores(d_pg, d_gp, THRESHOLDS)
    out = {f"cd{suffix}": cf["cd"], f"cd{suffix}_pct": 100 * cf["cd"], f"cd{suffix}_mm": 1000 * cf["cd"] * diag}
    if suffix:
        out[f"cd{suffix}_m"] = cf["cd"] * diag
    else:
        out.update(accuracy=cf["accuracy"], completeness=cf["completeness"])
    for i, k in enumerate(("1", "2")):
        out[f"fscore_{k}{suffix}"] = cf["fscore"][i]
        out[f"precision_{k}{suffix}"] = cf["precision"][i]
        out[f"recall_{k}{suffix}"] = cf["recall"][i]
    return out


def score_meshes(pred: trimesh.Trimesh, gt: trimesh.Trimesh, cfg: EvalConfig, canonical: bool) -> tuple[dict, dict]:
    """All geometry metrics of ``pred`` against ``gt`` (both metres) -> (metrics dict, arrays for the preview: the
    normalised samples ``pred`` (P, 3), ``pred_icp`` (after ICP), ``gt`` (G, 3) and each one's distance to the other
    surface, ``d_pred``, ``d_pred_icp`` (P,), ``d_gt``, ``d_gt_icp`` (G,))."""
    centre, diag = unit_normalisation(gt)
    pred_n = trimesh.Trimesh((pred.vertices - centre) / diag, pred.faces, process=False)
    gt_n = trimesh.Trimesh((gt.vertices - centre) / diag, gt.faces, process=False)
    p = sample_points(pred_n, cfg.n_points, cfg.seed)
    g = sample_points(gt_n, cfg.n_points, cfg.seed + 1)
    k = min(cfg.icp_points, cfg.n_points)
    reg = align_icp(p[:k], g[:k], starts=cfg.icp_starts, iterations=cfg.icp_iterations, scale=cfg.icp_scale)
    # refine the winning start on all samples (the subsample's matching noise limits its accuracy)
    reg.update(icp(p, g, reg["rotation"], reg["translation"], cfg.icp_iterations, cfg.icp_scale, initial_scale=reg["scale"]))
    p_icp = apply_similarity(p, reg["rotation"], reg["translation"], reg["scale"])
    pred_icp = trimesh.Trimesh(apply_similarity(pred_n.vertices, reg["rotation"], reg["translation"], reg["scale"]), pred_n.faces, process=False)
    arrays = {"pred": p, "pred_icp": p_icp, "gt": g, "d_pred_icp": surface_distances(p_icp, gt_n), "d_gt_icp": surface_distances(g, pred_icp)}
    out = {"gt_bbox_diagonal_m": diag, "gt_bbox_centre_m": centre.tolist(), **_scores(arrays["d_pred_icp"], arrays["d_gt_icp"], diag)}
    out["icp"] = {"scale_enabled": cfg.icp_scale, "starts": cfg.icp_starts, "start": reg["start"], "rotation": reg["rotation"].tolist(),
                  "translation_unit": reg["translation"].tolist(), "scale": reg["scale"], "rotation_deg": rotation_angle_deg(reg["rotation"]),
                  "rmse_unit": reg["rmse"], "iterations_refine": reg["iterations"], "points_starts": k, "points_refine": len(p)}
    if canonical:
        arrays.update(d_pred=surface_distances(p, gt_n), d_gt=surface_distances(g, pred_n))
        out.update(_scores(arrays["d_pred"], arrays["d_gt"], diag, "_canonical"))
    out.update(cd_hhor(pred, gt, samples=cfg.hhor_samples, seed=cfg.seed))
    return out, arrays


def _read_neus_metrics(path: str | Path | None) -> dict:
    if path is None:
        return {}
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot read NeuS metrics file {path}: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"NeuS metrics file {path} does not hold a JSON object")
    return data


def eval_preview(arrays: dict | None, pred: trimesh.Trimesh, metrics: dict, size: int = 240) -> np.ndarray:
    """Picture from 3 viewpoints: predicted samples after ICP coloured by distance to the GT (blue 0 -> red >= 2 %),
    GT samples coloured by distance to the prediction, and (canonical) the prediction without ICP."""
    if arrays is None:
        pts, fi = trimesh.sample.sample_surface(pred, 40_000, seed=0)
        rgb = pred.visual.vertex_colors[pred.faces[fi], :3].mean(1).astype(np.uint8) if pred.visual.kind == "vertex" else np.full((len(pts), 3), 180, np.uint8)
        return image_grid(views_of(pts, rgb), ["prediction (no GT mesh)", "", ""], columns=3, width=size)
    n = min(40_000, len(arrays["gt"]))
    g, p = arrays["gt"][:n], arrays["pred_icp"][:n]
    centre, extent = 0.5 * (g.min(0) + g.max(0)), float(np.linalg.norm(g.max(0) - g.min(0)))
    tiles = views_of(p, distance_colors(arrays["d_pred_icp"][:n], THRESHOLDS[1]), None, size, centre, extent)
    tiles += views_of(g, distance_colors(arrays["d_gt_icp"][:n], THRESHOLDS[1]), None, size, centre, extent)
    captions = [f"pred after ICP: CD {metrics['cd_pct']:.2f}%", "colour: dist. to GT", "blue 0 .. red >=2%",
                f"GT: F@1% {metrics['fscore_1']:.2f}", "colour: dist. to pred", ""]
    if "d_pred" in arrays:
        tiles += views_of(arrays["pred"][:n], distance_colors(arrays["d_pred"][:n], THRESHOLDS[1]), None, size, centre, extent)
        captions += [f"pred, no ICP: CD {metrics['cd_canonical_pct']:.2f}%", "", ""]
    return image_grid(tiles, captions, columns=3, width=size)


def evaluate_object(mesh_path: str | Path, gt_mesh_path: str | Path | None, neus_metrics_path: str | Path | None,
                    out_json: str | Path, preview_jpg: str | Path, cfg: EvalConfig, canonical: bool) -> dict:
    """Score the object mesh ``mesh_path`` against ``gt_mesh_path`` (.ply/.obj/.glb, or None) and write the JSON.

    ``canonical``: the GT mesh is in the hand-canonical frame (synthetic captures), so the metrics are also computed
    without ICP. Writes ``out_json`` and ``preview_jpg`` atomically; returns the JSON's dict (keys: module docstring).
    """
    from hhor.video import write_image

    pred = load_mesh(mesh_path, what="predicted mesh")
    neus = _read_neus_metrics(neus_metrics_path)
    result = {"mesh": str(mesh_path), "gt_mesh": None if gt_mesh_path is None else str(gt_mesh_path), "has_gt": gt_mesh_path is not None,
              "canonical": bool(canonical and gt_mesh_path is not None), "note": None, "normalisation": NORMALISATION,
              "n_points": cfg.n_points, "fscore_thresholds": list(THRESHOLDS),
              "holdout_psnr_fg": neus.get("holdout_psnr_fg"), "holdout_psnr_object": neus.get("holdout_psnr_object"),
              "vertices_pred": len(pred.vertices), "faces_pred": len(pred.faces), "watertight_pred": bool(pred.is_watertight),
              **{k: None for k in GEOMETRY_KEYS}}
    arrays = None
    if gt_mesh_path is None:
        result["note"] = "no ground-truth mesh for this object: geometry metrics are null"
    else:
        gt = load_mesh(gt_mesh_path, what="ground-truth mesh")
        try:
            metrics, arrays = score_meshes(pred, gt, cfg, canonical)
        except ValueError as err:
            raise ValueError(f"cannot score {mesh_path} against {gt_mesh_path}: {err}") from None
        result.update(metrics, vertices_gt=len(gt.vertices), faces_gt=len(gt.faces))
    write_image(preview_jpg, eval_preview(arrays, pred, result))
    write_json(result, out_json)
    return to_jsonable(result)
