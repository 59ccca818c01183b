"""The Snakemake DAG, by dry runs. Ground truth enters only the scoring rules: the DAG of the default tables (the
method, results/) has no non-scoring job that reads a synthetic capture's gt/ or gt_mesh.ply, and a ground-truth
input asked of the method's tree is refused; the oracle tree (results/oracle/) is where NeuS may train on ground
truth. Per-object overrides are range-checked like config.yaml."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
SCORING_RULES = {"evaluate", "score_tracking", "score_tracking_per_frame", "score_masks"}


def _dry_run(work, *targets, configs=()):
    cmd = [str(SNAKEMAKE), *targets, "-n", "-s", str(ROOT / "Snakefile"), "--cores", "1"]
    if configs:
        cmd += ["--configfile", *configs]
    return subprocess.run(cmd, cwd=work, capture_output=True, text=True)


def _jobs(output: str) -> list[tuple[str, list[str]]]:
    """(rule, input files) of each job a dry run lists."""
    jobs = []
    for block in re.split(r"\n(?=(?:local)?rule \w+:)", output):
        head = re.match(r"(?:local)?rule (\w+):", block)
        if head:
            inputs = re.search(r"^\s+input: (.*)$", block, re.M)
            jobs.append((head.group(1), inputs.group(1).split(", ") if inputs else []))
    return jobs


def _reads_groundtruth(path: str) -> bool:
    return "/gt/" in path or Path(path).name.startswith("gt_mesh")


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    work = tmp_path_factory.mktemp("dag")
    shutil.copytree(ROOT / "config", work / "config")
    return work


def test_no_rule_but_scoring_reads_groundtruth_in_the_default_tables(work):
    run = _dry_run(work, "results/table1.csv", "results/ablation.csv", "results/hand_tracking.csv",
                   "results/ycb_orange/eval/masks.json")
    assert run.returncode == 0, run.stderr[-3000:]
    jobs = _jobs(run.stdout)
    rules = {rule for rule, _ in jobs}
    assert {"train_neus", "fit_hand", "make_masks", "evaluate", "score_tracking", "score_masks"} <= rules
    readers = {rule for rule, inputs in jobs if any(map(_reads_groundtruth, inputs))}
    assert readers and readers <= SCORING_RULES, readers - SCORING_RULES
    assert "groundtruth_cameras" not in rules
    # NeuS trains on the tracked cameras and the estimated maps of the method's own tree.
    neus_inputs = [inputs for rule, inputs in jobs if rule == "train_neus"]
    assert all(any(p.endswith("/hand/cameras.npz") for p in inputs) for inputs in neus_inputs)
    assert all(any(re.fullmatch(r"results/\w+/masks/labels", p) for p in inputs) for inputs in neus_inputs)


def test_the_oracle_tree_trains_on_groundtruth_beside_the_method(work):
    run = _dry_run(work, "results/table1.csv", "results/oracle/table1.csv")
    assert run.returncode == 0, run.stderr[-3000:]
    jobs = _jobs(run.stdout)
    oracle = [inputs for rule, inputs in jobs if rule == "train_neus" and any("neus/cameras_gt" in p for p in inputs)]
    method = [inputs for rule, inputs in jobs if rule == "train_neus" and not any("neus/cameras_gt" in p for p in inputs)]
    assert len(oracle) == len(method) == 28
    assert all(any(p.endswith("gt/semantic.npz") for p in inputs) for inputs in oracle)
    # The oracle's bounding sphere comes from the same hand fit as the method's, not from the GT mesh.
    gt_cameras = [inputs for rule, inputs in jobs if rule == "groundtruth_cameras"]
    assert gt_cameras and all(not any(p.endswith("gt_mesh.ply") for p in inputs) for inputs in gt_cameras)
    assert all(any(p.endswith("/hand/fit.npz") for p in inputs) for inputs in gt_cameras)


@pytest.mark.parametrize("setting", [{"neus": {"cameras": "groundtruth"}}, {"neus": {"semantics": "groundtruth"}},
                                     {"masks": {"source": "groundtruth"}}, {"keypoints": {"detector": "groundtruth"}}])
def test_a_groundtruth_input_in_the_method_tree_is_refused(work, setting):
    (work / "gt.yaml").write_text(yaml.safe_dump(setting))
    run = _dry_run(work, "results/ycb_orange/neus/ours/mesh.ply", configs=("gt.yaml",))
    section, values = next(iter(setting.items()))
    key, value = next(iter(values.items()))
    out = run.stdout + run.stderr
    assert run.returncode != 0 and f"{section}.{key}: {value}" in out and "results/oracle/" in out, out[-2000:]


def test_the_oracle_profile_is_not_a_configfile(work):
    run = _dry_run(work, "results/table1.csv", configs=(str(ROOT / "config/profiles/oracle.yaml"),))
    assert run.returncode != 0 and "neus.cameras: groundtruth" in run.stdout + run.stderr


@pytest.mark.parametrize("override, message", [("neus.iterations=-5", "neus.iterations: -5 is less than the minimum of 1"),
                                               ("neus.batch_rays=0", "neus.batch_rays: 0 is less than the minimum of 1")])
def test_override_values_are_range_checked(tmp_path, override, message):
    shutil.copytree(ROOT / "config", tmp_path / "config")
    sheet = tmp_path / "config" / "objects.tsv"
    lines = sheet.read_text().splitlines()
    lines = [line + ("\toverrides" if i == 0 else f"\t{override}" if line.startswith("ycb_orange\t") else "\t")
             for i, line in enumerate(lines)]
    sheet.write_text("\n".join(lines) + "\n")
    run = _dry_run(tmp_path, "results/ycb_lemon/neus/ours/mesh.ply")
    out = run.stdout + run.stderr
    assert run.returncode != 0 and "object 'ycb_orange'" in out and message in out, out[-2000:]


def test_a_capture_without_background_photo_fails_in_its_own_job_not_the_dag(tmp_path):
    """The DAG of two real captures builds although one lacks bg.*: that capture's extract_frames job will fail
    (hhor.frames.extract_video_frames, tested in test_frames), the other object's jobs run (-k)."""
    shutil.copytree(ROOT / "config", tmp_path / "config")
    rows = []
    for name, files in (("mug", ("video.mp4", "bg.png")), ("cup", ("video.mp4",))):
        (tmp_path / name).mkdir()
        for f in files:
            (tmp_path / name / f).write_bytes(b"")  # only located in a dry run, never read
        rows.append(f"{name}\t{name}\tdaily\tfalse\t{tmp_path / name}")
    (tmp_path / "mine.tsv").write_text("id\tname\tsubset\thas_gt\tsource\n" + "\n".join(rows) + "\n")
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump({"dataset": {"objects": "mine.tsv", "only": []}}))
    run = _dry_run(tmp_path, "results/mug/frames", "results/cup/frames", configs=("mine.yaml",))
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    frames = {tuple(inputs) for rule, inputs in _jobs(run.stdout) if rule == "extract_frames"}
    assert frames == {(str(tmp_path / "mug" / "video.mp4"), str(tmp_path / "mug" / "bg.png")), (str(tmp_path / "cup" / "video.mp4"),)}


def test_a_failing_job_shows_its_error_on_the_console(tmp_path):
    """A real (not dry) run of extract_frames on an empty video: the job's traceback goes to its log, and the
    exception's one line to the console, beside Snakemake's 'Error in rule extract_frames'."""
    import cv2
    import numpy as np

    shutil.copytree(ROOT / "config", tmp_path / "config")
    (tmp_path / "mug").mkdir()
    (tmp_path / "mug" / "video.mp4").write_bytes(b"")
    cv2.imwrite(str(tmp_path / "mug" / "bg.png"), np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "mine.tsv").write_text(f"id\tname\tsubset\thas_gt\tsource\nmug\tMug\tdaily\tfalse\t{tmp_path / 'mug'}\n")
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump({"dataset": {"objects": "mine.tsv", "only": []}}))
    cmd = [str(SNAKEMAKE), "results/mug/frames", "-s", str(ROOT / "Snakefile"), "--cores", "1", "--configfile", "mine.yaml"]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    out = run.stdout + run.stderr
    assert run.returncode != 0 and "Error in rule extract_frames" in out, out[-2000:]
    assert re.search(r"^ValueError: cannot read video .*video\.mp4", out, re.M), out[-2000:]
    assert "Traceback" in (tmp_path / "logs" / "results" / "extract_frames" / "mug.log").read_text()
