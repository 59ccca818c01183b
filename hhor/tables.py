"""The paper's tables from the per-object metric files (pandas): Table 1, the ablation, hand tracking.

Every table is built from the JSON files the stages write (``results/<id>/eval/<variant>.json`` from
:func:`hhor.eval.evaluate.evaluate_object`, ``results/<id>/eval/tracking[_per_frame].json`` from the scoring of the hand fit), so a
table is always consistent with the per-object results next to it. Means are over the objects that have a value
(NaN where a metric is undefined, e.g. no GT mesh).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

# Table 1 / ablation metrics: column name -> key in the evaluation JSON.
EVAL_METRICS = {
    "cd": "cd",  # Chamfer after unit-size normalisation and rigid ICP (see hhor.eval.geometry)
    "fscore_1": "fscore_1",  # F-score at 1 % of the unit size, after ICP
    "fscore_2": "fscore_2",
    "cd_canonical_pct": "cd_canonical_pct",  # Chamfer in the hand-canonical frame, % of the GT bbox diagonal
    "cd_hhor": "cd_hhor",  # the original release's vertex-summed definition, for comparison with the paper
    "psnr_object": "holdout_psnr_object",  # held-out PSNR over the object's pixels
}
# Paper's names of the ablation steps (each adds one component to the previous row).
ABLATION_NAMES = {"vanilla": "NeuS", "camera": "+camera", "deformation": "+deformation (object-rigid)",
                  "deformation_field": "+deformation (SE(3) field, the paper's)", "ours": "+guiding (ours)",
                  "ours_head": "ours, mesh labels from the semantic head (the paper's split)"}
# Hand-tracking metrics: column name -> key in the scoring rule's tracking.json (the fit's metrics.json + its scores).
HAND_METRICS = {
    "detection_rate": "detection_rate",
    "keypoint_error_px": "keypoint_error_px_median",
    "reprojection_error_px": "reprojection_error_px_median",
    "rotation_error_deg": "rotation_error_deg_median",
    "translation_error_mm": "translation_error_mm_median",
    "observed_fraction": "observed_fraction",  # frames kept by the fit; the next four are over these alone
    "rotation_error_deg_observed": "rotation_error_deg_median_observed",
    "rotation_error_deg_max_observed": "rotation_error_deg_max_observed",
    "translation_error_mm_observed": "translation_error_mm_median_observed",
    "surface_misfit_px_observed": "surface_misfit_px_median_observed",  # how far the cameras disagree about the object
    "surface_misfit_px_mean_observed": "surface_misfit_px_mean_observed",  # ... and its mean, which shows bad frames
    "fit_seconds": "fit_seconds",
}


def read_json(path: str | Path) -> dict:
    """A metrics JSON file; a missing or corrupt file raises ValueError naming it."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot read metrics file {path}: {err}") from None


def _value(record: Mapping, key: str) -> float:
    value = record.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else np.nan


def evaluation_frame(evaluations: Mapping[tuple[str, str], Mapping]) -> pd.DataFrame:
    """Long table of {(object, variant): evaluation JSON} -> columns object, variant, *EVAL_METRICS."""
    rows = [{"object": obj, "variant": variant, **{c: _value(rec, k) for c, k in EVAL_METRICS.items()}}
            for (obj, variant), rec in evaluations.items()]
    return pd.DataFrame(rows, columns=["object", "variant", *EVAL_METRICS])


def _with_means(table: pd.DataFrame, sheet: Mapping[str, Mapping]) -> pd.DataFrame:
    """Rows per object plus ``mean_<subset>`` rows per subset and an overall ``mean`` row."""
    table = table.copy()
    table.insert(0, "name", [sheet[o]["name"] for o in table.index])
    table.insert(1, "subset", [sheet[o]["subset"] for o in table.index])
    numeric = table.columns[2:]
    means = []
    for subset in sorted(table["subset"].unique()):
        part = table[table["subset"] == subset]
        means.append(pd.Series({"name": f"mean ({subset}, {len(part)})", "subset": subset, **part[numeric].mean()}, name=f"mean_{subset}"))
    means.append(pd.Series({"name": f"mean (all, {len(table)})", "subset": "all", **table[numeric].mean()}, name="mean"))
    out = pd.concat([table, pd.DataFrame(means)])
    out.index.name = "object"
    return out


def table1(evaluations: Mapping[tuple[str, str], Mapping], sheet: Mapping[str, Mapping],
           sources: Mapping[str, Mapping] | None = None, variants: tuple[str, ...] = ("vanilla", "ours")) -> pd.DataFrame:
    """Paper Table 1: one row per object (metric_variant columns, e.g. ``cd_vanilla``, ``cd_ours``), then means.

    ``sheet``: {object: {'name', 'subset'}}; ``sources``: {object: {'cameras', 'semantics'}} (what NeuS was trained
    on), added as columns so a table made with ground-truth cameras cannot be mistaken for the full pipeline's.
    """
    long = evaluation_frame(evaluations)
    wide = long[long["variant"].isin(variants)].pivot(index="object", columns="variant", values=list(EVAL_METRICS))
    wide.columns = [f"{metric}_{variant}" for metric, variant in wide.columns]
    order = [f"{m}_{v}" for m in EVAL_METRICS for v in variants if f"{m}_{v}" in wide.columns]
    objects = list(dict.fromkeys(long["object"]))
    table = _with_means(wide.loc[objects, order], sheet)
    if sources:
        for key in ("cameras", "semantics"):
            table[key] = [sources.get(o, {}).get(key, "") for o in table.index]
    return table


def ablation_table(evaluations: Mapping[tuple[str, str], Mapping], variants: tuple[str, ...]) -> pd.DataFrame:
    """Paper ablation: one row per variant (NeuS, +camera, +deformation, +guiding) with the means over objects."""
    long = evaluation_frame(evaluations)
    rows = []
    for variant in variants:
        part = long[long["variant"] == variant]
        rows.append({"variant": variant, "step": ABLATION_NAMES.get(variant, variant), "objects": len(part),
                     **part[list(EVAL_METRICS)].mean()})
    return pd.DataFrame(rows).set_index("variant")


def hand_tracking_table(shared: Mapping[str, Mapping], per_frame: Mapping[str, Mapping], sheet: Mapping[str, Mapping]) -> pd.DataFrame:
    """Camera and keypoint errors per object for the shared-parameter fit and the per-frame fit, then means."""
    rows = {}
    for obj in shared:
        row = {c: _value(shared[obj], k) for c, k in HAND_METRICS.items()}
        if obj in per_frame:
            row.update({f"per_frame_{c}": _value(per_frame[obj], k) for c, k in HAND_METRICS.items() if c != "detection_rate"})
        rows[obj] = row
    return _with_means(pd.DataFrame.from_dict(rows, orient="index"), sheet)


def write_csv(table: pd.DataFrame, path: str | Path) -> None:
    """Write ``table`` as CSV atomically (a temp file renamed into place), floats with 6 significant digits."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    table.to_csv(tmp, float_format="%.6g")
    os.replace(tmp, path)


# Captures table: column name -> (file, key); figures that need no ground truth, for any capture (real ones too).
CAPTURE_METRICS = {
    "frames": ("hand", "frames"),
    "detection_rate": ("hand", "detection_rate"),
    "side": ("hand", "side"),
    "observed_fraction": ("hand", "observed_fraction"),  # frames with a tracked camera, the ones NeuS uses
    "reprojection_error_px": ("hand", "reprojection_error_px_median"),
    "width": ("frames", "width"),
    "background": ("frames", "background"),  # photo | estimated
    "background_unknown_fraction": ("frames", "background_unknown_fraction"),
    "camera_motion_px": ("frames", "camera_motion_px"),
    "moving_camera": ("frames", "moving_camera"),
    "holdout_psnr_fg": ("neus", "holdout_psnr_fg"),  # held-out PSNR over the hand + object pixels, dB
    "holdout_psnr_object": ("neus", "holdout_psnr_object"),
}


def captures_table(records: Mapping[str, Mapping[str, Mapping]], sheet: Mapping[str, Mapping]) -> pd.DataFrame:
    """One row per object from {object: {'hand': fit metrics.json, 'frames': frames.json, 'neus': NeuS
    metrics.json}}: tracking and reconstruction figures that need no ground truth, and ``valid``: false (with
    the reason in ``note``) where the capture breaks the method's assumptions (a moving camera)."""
    rows = {}
    for obj, files in records.items():
        row = {"name": sheet[obj]["name"]}
        for column, (name, key) in CAPTURE_METRICS.items():
            value = files[name].get(key)
            row[column] = value if isinstance(value, (str, bool)) else _value(files[name], key)
        moving = bool(files["frames"].get("moving_camera"))
        row["valid"] = not moving
        row["note"] = (f"the camera moves ({row['camera_motion_px']:.1f} px over the clip): the method assumes a still "
                       f"camera, so this mesh is not a reconstruction" if moving else "")
        rows[obj] = row
    table = pd.DataFrame.from_dict(rows, orient="index", columns=["name", *CAPTURE_METRICS, "valid", "note"])
    table.index.name = "object"
    return table
