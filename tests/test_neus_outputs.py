"""NeuS stage outputs: the held-out frame of short or badly tracked captures, resume logs and totals, the compact
checkpoint and :func:`load_model`, the ``deformation_field`` variant."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from hhor.config import NeusConfig
from hhor.neus import outputs
from hhor.neus.checkpoint import CHECKPOINT_FILE, RESUME_FILE, load_model
from hhor.neus.data import holdout_mask, load_scene, load_training_views, toy_scene, write_cameras
from hhor.neus.deformation import DeformationField, ObjectMotion
from hhor.neus.mesh import extract_mesh, mesh_from_checkpoint
from hhor.neus.outputs import OUTPUTS
from hhor.neus.stage import build_trainer, train_variant
from hhor.neus.trainer import Trainer
from hhor.neus.variants import VARIANTS

torch.set_num_threads(2)

TINY = replace(NeusConfig(), batch_rays=64, n_samples=8, n_importance=8, up_sample_steps=1, checkpoint_every=5, render_scale=0.5,
               device="cpu", pose_polish=0)


@pytest.fixture
def tiny_cfg():
    return TINY


def _write_capture(root, n=12, observed=None):
    """A frames directory, PNG semantic maps and cameras (flagged ``observed``) of n tiny frames: cameras at
    z = −2.5 looking at a unit-sphere scene, a square 'object' in the image middle."""
    from hhor.video import write_image

    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    labels = np.zeros((8, 10, 3), np.uint8)
    labels[2:6, 3:7] = 2
    for i in range(n):
        write_image(root / "images" / f"{i:06d}.png", np.where(labels > 0, 180, 20).astype(np.uint8))
        write_image(root / "labels" / f"{i:06d}.png", labels)
    write_image(root / "bg.png", np.full((8, 10, 3), 20, np.uint8))
    (root / "frames.json").write_text(json.dumps({"source_indices": list(range(n)), "width": 10, "height": 8}))
    w2c = np.tile(np.eye(4), (n, 1, 1))
    w2c[:, 0, 3] = 0.01 * np.arange(n)
    w2c[:, 2, 3] = 2.5
    points = np.random.default_rng(0).normal(size=(20, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    write_cameras(root / "cams", np.array([[12.0, 0, 5], [0, 12.0, 4], [0, 0, 1]]), w2c, points, 1.0)
    if observed is not None:
        cams = dict(np.load(root / "cams" / "cameras.npz"))
        np.savez(root / "cams" / "cameras.npz", **cams, observed=observed)


def test_holdout_mask_falls_back_to_the_middle_observed_frame():
    """The regular frames (i % every == every // 2) that are observed; none of them observed, the middle one of the
    observed frames; fewer than 2 observed, none."""
    assert np.flatnonzero(holdout_mask(20, 10)).tolist() == [5, 15]
    observed = np.ones(20, bool)
    observed[15] = False
    assert np.flatnonzero(holdout_mask(20, 10, observed)).tolist() == [5]  # one regular frame left: no fallback
    observed[5] = False
    assert np.flatnonzero(holdout_mask(20, 10, observed)).tolist() == [10]
    assert np.flatnonzero(holdout_mask(4, 10)).tolist() == [2]  # too short for the regular rule
    assert np.flatnonzero(holdout_mask(6, 0)).tolist() == [3]
    assert not holdout_mask(12, 10, np.arange(12) == 4).any()


def test_a_capture_whose_regular_holdout_frame_is_unobserved_still_holds_one_out(tmp_path, tiny_cfg, capsys):
    """12 frames, frame 5 (the only i % 10 == 5) untracked: frame 6, the middle observed frame, is held out (and
    said so in the log), the mesh's views leave it out too, and the training writes every ``train_neus`` output."""
    observed = np.ones(12, bool)
    observed[5] = False
    _write_capture(tmp_path, observed=observed)
    scene = load_scene(tmp_path, tmp_path / "cams", tmp_path / "labels", holdout_every=10)
    assert scene.holdout_ids.tolist() == [6] and scene.train_ids.tolist() == [0, 1, 2, 3, 4, 7, 8, 9, 10, 11]
    err = capsys.readouterr().err
    assert "none of the frames held out by neus.holdout_every 10 has an observed camera" in err and "holding out frame 6" in err
    assert str(tmp_path / "cams" / "cameras.npz") in err
    _, views, _ = load_training_views(tmp_path, tmp_path / "cams" / "cameras.npz", tmp_path / "labels", 10)
    assert len(views) == 10
    out = tmp_path / "out"
    metrics = train_variant(tmp_path, tmp_path / "cams", tmp_path / "labels", out, "vanilla", replace(tiny_cfg, iterations=2), threads=1)
    assert metrics["holdout_ids"] == [6] and metrics["iterations"] == 2
    assert all((out / name).is_file() for name in OUTPUTS) and not (out / RESUME_FILE).exists()


def test_a_capture_with_one_observed_frame_fails_before_training(tmp_path, tiny_cfg):
    """With a single observed frame nothing can be both trained on and held out: a clear error naming the cameras
    file, before anything is trained or written."""
    _write_capture(tmp_path, observed=np.arange(12) == 4)
    cameras = tmp_path / "cams" / "cameras.npz"
    with pytest.raises(ValueError, match=rf"{cameras}: only 1 of 12 frames has an observed camera; NeuS needs at least 2"):
        train_variant(tmp_path, tmp_path / "cams", tmp_path / "labels", tmp_path / "out", "vanilla", tiny_cfg, threads=1)
    assert not (tmp_path / "out").exists()


def test_resume_state_stays_until_every_output_is_written(tmp_path, tiny_cfg, monkeypatch, capsys):
    """A ``write_outputs`` that fails (here: ``holdout.jpg`` not written) keeps ``resume.pt``; the rerun goes on
    from it at its end, trains nothing, and writes the outputs."""
    trainer = Trainer(toy_scene(), replace(tiny_cfg, iterations=3), "vanilla", tmp_path)
    stats = trainer.train(progress_bar=False)
    monkeypatch.setattr(outputs, "write_image", lambda path, image: None)
    with pytest.raises(RuntimeError, match=r"holdout.jpg not written .*resume.pt is kept"):
        trainer.write_outputs(stats)
    assert (tmp_path / RESUME_FILE).is_file()
    monkeypatch.undo()
    rerun = Trainer(toy_scene(), replace(tiny_cfg, iterations=3), "vanilla", tmp_path)
    stats = rerun.train(progress_bar=False)
    assert "resumed at iteration 3 of 3" in capsys.readouterr().err and stats["resumed_at"] == [3]
    rerun.write_outputs(stats)
    assert all((tmp_path / name).is_file() for name in OUTPUTS) and not (tmp_path / RESUME_FILE).exists()


def test_a_resumed_training_logs_it_and_reports_the_totals_of_the_whole_training(tmp_path, tiny_cfg, capsys):
    """Stopped after 5 of 10 iterations and resumed in a new trainer: the log says where it went on, and the
    totals (iterations, mean losses over all 10 steps) are those of an uninterrupted training, the time at least
    the first segment's; ``metrics.json`` carries them."""
    cfg = replace(tiny_cfg, iterations=10)
    straight = Trainer(toy_scene(), cfg, "camera", tmp_path / "straight")
    whole = straight.train(progress_bar=False)
    first = Trainer(toy_scene(), cfg, "camera", tmp_path / "run").train(iterations=5, progress_bar=False)
    assert first["iterations"] == 5 and first["resumed_at"] == [] and first["seconds"] > 0
    assert "resumed" not in capsys.readouterr().err
    resumed = Trainer(toy_scene(), cfg, "camera", tmp_path / "run")
    totals = resumed.train(progress_bar=False)
    assert f"NeuS camera: resumed at iteration 5 of 10 from {tmp_path / 'run' / RESUME_FILE}" in capsys.readouterr().err
    assert totals["iterations"] == whole["iterations"] == 10 and totals["resumed_at"] == [5]
    assert totals["seconds"] >= first["seconds"] and totals["it_per_s"] == pytest.approx(10 / totals["seconds"])
    assert set(totals["mean_losses"]) == {"loss", "color", "mask", "eikonal", "semantic"}
    assert totals["mean_losses"] == whole["mean_losses"]  # the same 10 steps, bit for bit
    assert totals["mean_losses"] != first["mean_losses"] and totals["loss"] == whole["loss"]
    resumed.write_outputs(totals)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["iterations"] == 10 and metrics["resumed_at"] == [5] and metrics["seconds"] == pytest.approx(totals["seconds"])
    assert metrics["mean_losses"] == pytest.approx(whole["mean_losses"])


def _vertex_distance(a, b) -> float:
    """Symmetric largest nearest-neighbour distance between two meshes' vertices (the Hausdorff distance of them)."""
    a, b = np.asarray(a.vertices), np.asarray(b.vertices)
    return float(max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()))


def test_the_finished_checkpoint_is_compact_and_meshes_like_the_trained_model(tmp_path, tiny_cfg):
    """``checkpoint.pt`` has no optimiser moments and a float16 grid: a sixth of the resumable state at
    ``grid_resolution`` 128; :func:`load_model` builds the renderer and pose corrections alone from it, and its
    mesh is the trained model's within 5 % of a marching-cubes cell (the SDF within 1e-4)."""
    trainer = Trainer(toy_scene(), replace(tiny_cfg, iterations=20), "ours", tmp_path)
    stats = trainer.train(progress_bar=False)
    resume_size = (tmp_path / RESUME_FILE).stat().st_size
    trainer.write_outputs(stats)
    compact = torch.load(tmp_path / CHECKPOINT_FILE, weights_only=False)
    assert compact["compact"] and not {"optimizer", "sampler", "torch_rng"} & set(compact)
    assert compact["model"]["field.grid.table"].dtype == torch.float16 and compact["iteration"] == 20
    assert compact["config"]["iterations"] == 20 and compact["fingerprint"] == trainer.fingerprint
    assert (tmp_path / CHECKPOINT_FILE).stat().st_size < 0.2 * resume_size
    trained = load_model(tmp_path / CHECKPOINT_FILE)
    assert trained.variant == "ours" and trained.iteration == 20 and trained.totals["steps"] == 20
    assert isinstance(trained.renderer.deformation, ObjectMotion) and torch.equal(trained.renderer.gate_volume, trainer.model.gate_volume)
    assert torch.equal(trained.poses.xi, trainer.poses.xi.detach())
    assert trained.renderer.s_floor == pytest.approx(trainer.model.s_floor)
    x = torch.rand(4096, 3) * 2 - 1
    with torch.no_grad():
        assert (trained.renderer.field.sdf(x) - trainer.model.field.sdf(x)).abs().max() < 1e-4
    resolution = 48
    reference = extract_mesh(trainer.model, trainer.scene.scale_mat, resolution)
    mesh = mesh_from_checkpoint(tmp_path / CHECKPOINT_FILE, tmp_path / "mesh.ply", replace(tiny_cfg, mesh_resolution=resolution,
                                                                                             mesh_labels="head"))
    assert (tmp_path / "mesh.ply").is_file() and len(mesh.faces) > 0
    assert _vertex_distance(mesh, reference) < 0.05 * 2 / (resolution - 1)
    restored = build_trainer(tmp_path / CHECKPOINT_FILE, tiny_cfg)  # the trainer path reads it too
    assert restored.iteration == 20 and torch.equal(restored.poses.xi.detach(), trainer.poses.xi.detach())
    with pytest.raises(ValueError, match="no optimiser state"):  # a compact checkpoint is not a state to train on from
        Trainer(toy_scene(), replace(tiny_cfg, iterations=40), "ours", tmp_path / "more").load(tmp_path / CHECKPOINT_FILE)


def test_deformation_field_variant_builds_the_field_whatever_the_config_says(tmp_path, tiny_cfg):
    """``deformation_field`` is ``deformation`` (pose refinement + deformation, no guided sampling) with the
    per-point SE(3) field even where the config says ``object_rigid``; its outputs and checkpoint say so."""
    assert VARIANTS["deformation_field"] == replace(VARIANTS["deformation"], deformation_model="field")
    cfg = replace(tiny_cfg, iterations=3, deformation_model="object_rigid")
    assert isinstance(Trainer(toy_scene(), cfg, "deformation", tmp_path / "rigid").model.deformation, ObjectMotion)
    trainer = Trainer(toy_scene(), cfg, "deformation_field", tmp_path)
    assert isinstance(trainer.model.deformation, DeformationField) and trainer.poses is not None
    assert trainer.sampler.start is None and trainer.cfg.deformation_model == "field"
    metrics = trainer.write_outputs(trainer.train(progress_bar=False))
    assert metrics["variant"] == "deformation_field" and metrics["deformation_model"] == "field"
    assert np.isfinite(metrics["mean_losses"]["deformation"])
    trained = load_model(tmp_path / CHECKPOINT_FILE, cfg=cfg)
    assert trained.variant == "deformation_field" and isinstance(trained.renderer.deformation, DeformationField)
    again = Trainer(toy_scene(), cfg, "deformation_field", tmp_path)  # the finished training, found again
    assert again.train(progress_bar=False)["iterations"] == 3
