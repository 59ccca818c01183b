"""End to end through Snakemake on a tiny config: synthetic captures rendered, their frames, then the whole chain
to ``results/table1.csv`` with the quick budget (the method: tracked cameras, estimated maps), the oracle's
``results/oracle/table1.csv`` beside it, and the HTML report."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    work = tmp_path_factory.mktemp("workflow")
    shutil.copytree(ROOT / "config", work / "config")
    tiny = {
        "dataset": {"only": ["ycb_orange", "beethoven", "card"]},
        "synthesize": {"width": 192, "height": 144, "duration_s": 2.0, "hand_distance_m": 0.33},
        "frames": {"fps": 6.0},
    }
    (work / "tiny.yaml").write_text(yaml.safe_dump(tiny))
    return work


def _command(*targets, configs=()):
    # targets first: --configfile takes several values (later files override earlier ones)
    return [str(SNAKEMAKE), *targets, "-s", str(ROOT / "Snakefile"), "--cores", "2",
            "--configfile", str(ROOT / "config/profiles/quick.yaml"), "tiny.yaml", *configs]


def _snakemake(work, *targets, configs=()):
    return subprocess.run(_command(*targets, configs=configs), cwd=work, capture_output=True, text=True, check=False)


def test_render_and_extract_two_objects(workdir):
    run = _snakemake(workdir, "results/ycb_orange/frames", "results/card/frames")
    assert run.returncode == 0, run.stderr[-3000:]
    for obj in ("ycb_orange", "card"):
        cap = workdir / "data" / "synthetic" / obj
        gt = np.load(cap / "gt" / "capture.npz")
        labels = np.load(cap / "gt" / "semantic.npz")["labels"]
        assert labels.shape == (60, 144, 192)
        assert set(np.unique(labels)) >= {0, 1, 2}
        assert gt["w2c"].shape == (60, 4, 4) and gt["keypoints_2d"].shape == (60, 21, 2)
        meta = json.loads((workdir / "results" / obj / "frames" / "frames.json").read_text())
        assert meta["source_indices"] == list(range(0, 60, 5))
        assert len(list((workdir / "results" / obj / "frames" / "images").glob("*.png"))) == 12
        assert (workdir / "logs" / "synthesize_capture" / f"{obj}.log").is_file()
    # Nothing left to do: a second run does not redo finished work.
    again = _snakemake(workdir, "results/ycb_orange/frames", "-n")
    assert again.returncode == 0 and "Nothing to be done" in again.stdout + again.stderr


def test_bad_config_key_is_reported(workdir):
    (workdir / "bad.yaml").write_text(yaml.safe_dump({"frames": {"fsp": 3}}))
    cmd = [str(SNAKEMAKE), "-s", str(ROOT / "Snakefile"), "-n", "--configfile", "bad.yaml"]
    run = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True)
    assert run.returncode != 0 and "fsp" in run.stdout + run.stderr


def test_table1_on_two_objects_then_rerun_one(workdir):
    run = _snakemake(workdir, "results/table1.csv", "results/oracle/table1.csv")
    assert run.returncode == 0, run.stderr[-3000:]
    import pandas as pd

    objects = ["ycb_orange", "beethoven"]
    for tree, cameras, semantics in (("results", "tracked", "masks"), ("results/oracle", "groundtruth", "groundtruth")):
        table = pd.read_csv(workdir / tree / "table1.csv", index_col="object")
        assert list(table.index) == [*objects, "mean_daily", "mean_sculpture", "mean"]  # card has no GT
        for obj in objects:
            for variant in ("vanilla", "ours"):
                ev = json.loads((workdir / tree / obj / "eval" / f"{variant}.json").read_text())
                assert table.loc[obj, f"cd_{variant}"] == pytest.approx(ev["cd"], rel=1e-5)
                assert ev["cd"] > 0 and 0 <= ev["fscore_1"] <= ev["fscore_2"] <= 1
                assert (workdir / tree / obj / "neus" / variant / "object_filled.ply").is_file()
        assert table.loc["mean", "cd_ours"] == pytest.approx(table.loc[objects, "cd_ours"].mean(), rel=1e-5)
        assert (table.loc[objects, "cameras"] == cameras).all() and (table.loc[objects, "semantics"] == semantics).all()
    # The two trees share the frames and the hand tracking, and nothing else.
    assert not (workdir / "results" / "oracle" / "ycb_orange" / "hand").exists()
    assert (workdir / "results" / "oracle" / "ycb_orange" / "neus" / "cameras_gt" / "cameras_sphere.npz").is_file()

    # A per-object override in the sheet reruns that object only.
    sheet = workdir / "config" / "objects.tsv"
    lines = sheet.read_text().splitlines()
    lines[0] += "\toverrides"
    lines = [line + ("\tneus.iterations=60" if line.startswith("beethoven\t") else "\t" if i else "") for i, line in enumerate(lines)]
    sheet.write_text("\n".join(lines) + "\n")
    dry = _snakemake(workdir, "results/table1.csv", "-n")
    assert dry.returncode == 0, dry.stderr[-3000:]
    train = [job for job in (dry.stdout + dry.stderr).split("rule ")[1:] if job.startswith("train_neus:")]
    assert len(train) == 2 and all("obj=beethoven" in job for job in train), dry.stdout[-3000:]

    report = _snakemake(workdir, "results/table1.csv", "--report", "report.html")
    assert report.returncode == 0, report.stderr[-3000:]
    assert (workdir / "report.html").stat().st_size > 10_000


def _interruptible_session():
    """In the child before exec: a process group of its own that Ctrl-C (SIGINT) reaches as at a terminal, also
    when the tests run in the background, where the shell has SIGINT ignored and children inherit that."""
    os.setsid()
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_a_stopped_training_goes_on_where_it_was(workdir):
    """Ctrl-C during a NeuS training, then the same command: Snakemake deletes a job's outputs before it runs the
    job again, and the training goes on from its ``resume.pt`` (not an output) instead of from iteration 0."""
    (workdir / "resume.yaml").write_text(yaml.safe_dump({"neus": {"iterations": 600, "checkpoint_every": 20}}))
    target, out = "results/ycb_orange/neus/camera/checkpoint.pt", workdir / "results/ycb_orange/neus/camera"
    run = subprocess.Popen(_command(target, configs=("resume.yaml",)), cwd=workdir, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, preexec_fn=_interruptible_session)
    deadline = time.monotonic() + 600
    while not (out / "resume.pt").is_file():
        assert run.poll() is None and time.monotonic() < deadline, "the training ended or never saved"
        time.sleep(0.2)
    os.killpg(run.pid, signal.SIGINT)
    run.wait(timeout=120)
    assert not (out / "checkpoint.pt").exists()
    stopped = torch.load(out / "resume.pt", weights_only=False)["iteration"]
    assert 0 < stopped < 600
    again = _snakemake(workdir, target, configs=("resume.yaml",))
    assert again.returncode == 0, again.stderr[-3000:]
    log = (workdir / "logs" / "results" / "train_neus" / "ycb_orange_camera.log").read_text()
    assert f"| {stopped}/600 [" in log and "| 0/600 [" not in log, log[-2000:]
    assert torch.load(out / "checkpoint.pt", weights_only=False)["iteration"] == 600 and not (out / "resume.pt").exists()


def test_real_capture_runs_the_method_and_has_no_oracle(workdir, tmp_path):
    cap = tmp_path / "mug"
    cap.mkdir()
    (cap / "video.mp4").write_bytes(b"")  # only located in a dry run, never read
    (cap / "bg.png").write_bytes(b"")
    (workdir / "mine.tsv").write_text(f"id\tname\tsubset\thas_gt\tsource\nmug\tMug\tdaily\tfalse\t{cap}\n")
    (workdir / "mine.yaml").write_text(yaml.safe_dump({"dataset": {"objects": "mine.tsv", "only": []}}))
    cmd = lambda target: [str(SNAKEMAKE), target, "-n", "-s", str(ROOT / "Snakefile"), "--configfile", "mine.yaml"]  # noqa: E731
    run = subprocess.run(cmd("results/mug/neus/ours/mesh.ply"), cwd=workdir, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "fit_hand" in run.stdout and "make_masks" in run.stdout
    run = subprocess.run(cmd("results/oracle/mug/neus/ours/mesh.ply"), cwd=workdir, capture_output=True, text=True)
    out = run.stdout + run.stderr
    assert run.returncode != 0 and "real capture" in out and "groundtruth needs a synthetic capture" in out, out[-2000:]


def test_own_capture_runs_the_full_method_to_a_closed_object(workdir, tmp_path):
    """A user's capture (a video and a background photo, no ground truth) through the method: MediaPipe keypoints,
    the hand fit's cameras, the estimated masks, NeuS, the mesh, the cut and the fill."""
    render = _snakemake(workdir, "data/synthetic/ycb_orange/video.mp4")  # the first test's render (nothing to do after it)
    assert render.returncode == 0, render.stderr[-3000:]
    cap = tmp_path / "mine"
    cap.mkdir()
    rendered = workdir / "data" / "synthetic" / "ycb_orange"  # used as a plain video here
    shutil.copy(rendered / "video.mp4", cap / "video.mp4")
    shutil.copy(rendered / "bg.png", cap / "bg.png")
    (workdir / "own.tsv").write_text(f"id\tname\tsubset\thas_gt\tsource\nmine\tMine\tdaily\tfalse\t{cap}\n")
    (workdir / "own.yaml").write_text(yaml.safe_dump({"dataset": {"objects": "own.tsv", "only": []}}))
    run = _snakemake(workdir, "results/mine/neus/vanilla/object_filled.ply", configs=["own.yaml"])
    assert run.returncode == 0, run.stderr[-3000:]
    out = workdir / "results" / "mine"
    cameras = np.load(out / "hand" / "cameras.npz")
    assert cameras["w2c"].shape == (12, 4, 4) and cameras["observed"].sum() >= 2
    metrics = json.loads((out / "hand" / "metrics.json").read_text())
    assert metrics["detector"] == "mediapipe" and "rotation_error_deg_median" not in metrics  # no GT to score against
    assert len(list((out / "masks" / "labels").glob("*.png"))) == 12
    filled = trimesh.load(out / "neus" / "vanilla" / "object_filled.ply")
    assert filled.is_watertight and len(filled.faces) > 100
