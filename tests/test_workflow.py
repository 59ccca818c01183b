"""End to end through Snakemake on a tiny config: two synthetic captures rendered, then their frames."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    work = tmp_path_factory.mktemp("workflow")
    shutil.copytree(ROOT / "config", work / "config")
    tiny = {
        "dataset": {"only": ["pingpong", "card"]},
        "synthesize": {"width": 192, "height": 144, "duration_s": 1.0},
        "frames": {"fps": 6.0},
    }
    (work / "tiny.yaml").write_text(yaml.safe_dump(tiny))
    return work


def _snakemake(work, *targets, check=True):
    # targets first: --configfile takes several values
    cmd = [str(SNAKEMAKE), *targets, "-s", str(ROOT / "Snakefile"), "--cores", "2", "--configfile", "tiny.yaml"]
    return subprocess.run(cmd, cwd=work, capture_output=True, text=True, check=False)


def test_render_and_extract_two_objects(workdir):
    run = _snakemake(workdir, "results/pingpong/frames", "results/card/frames")
    assert run.returncode == 0, run.stderr[-3000:]
    for obj in ("pingpong", "card"):
        cap = workdir / "data" / "synthetic" / obj
        gt = np.load(cap / "gt" / "capture.npz")
        labels = np.load(cap / "gt" / "semantic.npz")["labels"]
        assert labels.shape == (30, 144, 192)
        assert set(np.unique(labels)) >= {0, 1, 2}
        assert gt["w2c"].shape == (30, 4, 4) and gt["keypoints_2d"].shape == (30, 21, 2)
        meta = json.loads((workdir / "results" / obj / "frames" / "frames.json").read_text())
        assert meta["source_indices"] == [0, 5, 10, 15, 20, 25]
        assert len(list((workdir / "results" / obj / "frames" / "images").glob("*.png"))) == 6
        assert (workdir / "logs" / "synthesize_capture" / f"{obj}.log").is_file()
    # Nothing left to do: a second run does not redo finished work.
    again = _snakemake(workdir, "results/pingpong/frames", "-n")
    assert again.returncode == 0 and "Nothing to be done" in again.stdout + again.stderr


def test_bad_config_key_is_reported(workdir):
    (workdir / "bad.yaml").write_text(yaml.safe_dump({"frames": {"fsp": 3}}))
    cmd = [str(SNAKEMAKE), "-s", str(ROOT / "Snakefile"), "-n", "--configfile", "bad.yaml"]
    run = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True)
    assert run.returncode != 0 and "fsp" in run.stdout + run.stderr
