"""The tables are pivots and means of the per-object metric files: checked against direct computations."""

import json

import numpy as np
import pandas as pd
import pytest

from hhor.tables import ablation_table, captures_table, hand_tracking_table, read_json, table1, write_csv

SHEET = {"orange": {"name": "Orange", "subset": "daily"}, "cat": {"name": "Cat", "subset": "daily"},
         "david": {"name": "David", "subset": "sculpture"}}


def _evaluations(variants=("vanilla", "ours")):
    rng = np.random.default_rng(0)
    return {(o, v): {"cd": float(rng.uniform(0.001, 0.05)), "fscore_1": float(rng.uniform()), "fscore_2": float(rng.uniform()),
                     "cd_canonical_pct": float(rng.uniform(0.5, 9)), "cd_hhor": float(rng.uniform()),
                     "holdout_psnr_object": None if o == "david" else float(rng.uniform(15, 30))}
            for o in SHEET for v in variants}


def test_table1_rows_columns_and_means():
    ev = _evaluations()
    sources = {o: {"cameras": "tracked", "semantics": "masks"} for o in SHEET}
    t = table1(ev, SHEET, sources)
    assert list(t.index) == ["orange", "cat", "david", "mean_daily", "mean_sculpture", "mean"]
    assert t.loc["cat", "cd_ours"] == ev["cat", "ours"]["cd"]
    assert t.loc["mean_daily", "cd_vanilla"] == pytest.approx((ev["orange", "vanilla"]["cd"] + ev["cat", "vanilla"]["cd"]) / 2)
    assert t.loc["mean", "fscore_1_ours"] == pytest.approx(np.mean([ev[o, "ours"]["fscore_1"] for o in SHEET]))
    # a metric missing for one object (None in its JSON) is NaN there and left out of the means
    assert np.isnan(t.loc["david", "psnr_object_ours"]) and np.isnan(t.loc["mean_sculpture", "psnr_object_ours"])
    assert t.loc["mean", "psnr_object_ours"] == pytest.approx(t.loc["mean_daily", "psnr_object_ours"])
    assert (t.loc[list(SHEET), "cameras"] == "tracked").all() and t.loc["david", "subset"] == "sculpture"
    assert t.columns.get_loc("cd_vanilla") < t.columns.get_loc("cd_ours") < t.columns.get_loc("fscore_1_vanilla")


def test_ablation_means_per_variant():
    variants = ("vanilla", "camera", "deformation", "ours")
    ev = _evaluations(variants)
    t = ablation_table(ev, variants)
    assert list(t.index) == list(variants) and list(t["step"]) == ["NeuS", "+camera", "+deformation (object-rigid)", "+guiding (ours)"]
    assert t.loc["camera", "cd"] == pytest.approx(np.mean([ev[o, "camera"]["cd"] for o in SHEET]))
    assert (t["objects"] == 3).all()


def test_hand_tracking_shared_and_per_frame():
    shared = {o: {"rotation_error_deg_median": i + 1.0, "fit_seconds": 10.0 * (i + 1), "detection_rate": 0.8} for i, o in enumerate(SHEET)}
    per_frame = {o: {"rotation_error_deg_median": i + 3.0, "fit_seconds": 100.0} for i, o in enumerate(SHEET)}
    t = hand_tracking_table(shared, per_frame, SHEET)
    assert t.loc["cat", "rotation_error_deg"] == 2.0 and t.loc["cat", "per_frame_rotation_error_deg"] == 4.0
    assert t.loc["mean", "fit_seconds"] == pytest.approx(20.0) and t.loc["mean", "per_frame_fit_seconds"] == 100.0
    assert np.isnan(t.loc["orange", "keypoint_error_px"])  # absent from the JSON


def test_csv_round_trip_and_bad_json(tmp_path):
    t = table1(_evaluations(), SHEET)
    write_csv(t, tmp_path / "out" / "table1.csv")
    back = pd.read_csv(tmp_path / "out" / "table1.csv", index_col="object")
    assert back.loc["cat", "cd_ours"] == pytest.approx(t.loc["cat", "cd_ours"], rel=1e-5)
    assert not list((tmp_path / "out").glob(".*tmp"))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        read_json(bad)
    (tmp_path / "ok.json").write_text(json.dumps({"cd": 1}))
    assert read_json(tmp_path / "ok.json") == {"cd": 1}


def test_captures_table_lists_every_object_with_what_needs_no_ground_truth():
    sheet = {"fan": {"name": "Hand fan", "subset": "daily"}, "rc": {"name": "RC", "subset": "daily"}}
    records = {
        "fan": {"hand": {"frames": 100, "detection_rate": 1.0, "side": "right", "observed_fraction": 0.9,
                         "reprojection_error_px_median": 6.5},
                "frames": {"width": 640, "background": "estimated", "background_unknown_fraction": 0.14,
                           "camera_motion_px": None, "moving_camera": False},
                "neus": {"holdout_psnr_fg": 21.5, "holdout_psnr_object": 19.0}},
        "rc": {"hand": {"frames": 57, "detection_rate": 0.93, "side": "right", "observed_fraction": 0.5,
                        "reprojection_error_px_median": 20.0},
               "frames": {"width": 480, "background": "estimated", "camera_motion_px": 14.0, "moving_camera": True},
               "neus": {"holdout_psnr_fg": 12.0}},
    }
    t = captures_table(records, sheet)
    assert list(t.index) == ["fan", "rc"] and t.loc["fan", "side"] == "right"
    assert t.loc["fan", "holdout_psnr_fg"] == 21.5 and t.loc["fan", "reprojection_error_px"] == 6.5
    assert np.isnan(t.loc["fan", "camera_motion_px"]) and np.isnan(t.loc["rc", "background_unknown_fraction"])
    assert t.loc["fan", "valid"] and t.loc["fan", "note"] == ""
    assert not t.loc["rc", "valid"] and "camera moves (14.0 px" in t.loc["rc", "note"]
