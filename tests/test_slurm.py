"""One object to its mesh through a real SLURM with the CPU cluster profile (workflow/profiles/slurm-cpu and
snakemake-executor-plugin-slurm): every job an sbatch job on partition cpu, its state from squeue (the cluster has no
accounting database), the outputs on disk. Needs a running cluster: CI starts one on its own machine with
tests/slurm/start.sh (Debian's slurm-wlm: munged, slurmctld, slurmd, one node, partitions cpu and gpu, no GRES, no
accounting); elsewhere the test skips."""

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import trimesh
import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
# the method's chain of one quick object, each rule one SLURM job
RULES = {"synthesize_capture", "extract_frames", "detect_keypoints", "fit_hand", "make_masks", "train_neus",
         "extract_mesh"}


def _no_cluster() -> str | None:
    """Why the test cannot run here, or None."""
    if shutil.which("sinfo") is None:
        return "no SLURM here (sinfo not found); CI starts one with tests/slurm/start.sh"
    if importlib.util.find_spec("snakemake_executor_plugin_slurm") is None:
        return "snakemake-executor-plugin-slurm not installed (pip install -e '.[slurm]')"
    try:
        run = subprocess.run(["sinfo", "-h", "-p", "cpu", "-o", "%T"], capture_output=True, text=True, timeout=20)
    except subprocess.TimeoutExpired:
        return "sinfo timed out: slurmctld not answering (tests/slurm/start.sh starts it)"
    if run.returncode != 0:
        return f"SLURM daemons not up (tests/slurm/start.sh starts them): {run.stderr.strip()[:200]}"
    if not re.search(r"^(idle|mixed|allocated)", run.stdout, re.M):
        return f"no usable node in partition cpu: {run.stdout.strip() or 'no partition cpu'}"
    return None


_WHY_NOT = _no_cluster()
pytestmark = pytest.mark.skipif(_WHY_NOT is not None, reason=str(_WHY_NOT))


def _job(job_id: str) -> dict[str, str]:
    """`scontrol show job` of a job (without accounting, sacct knows nothing): its Key=Value fields."""
    out = subprocess.run(["scontrol", "show", "job", "-o", job_id], capture_output=True, text=True, check=True).stdout
    return dict(re.findall(r"(\w+)=(\S*)", out))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    work = tmp_path_factory.mktemp("slurm")
    shutil.copytree(ROOT / "config", work / "config")
    tiny = {"dataset": {"only": ["ycb_orange"]},
            "synthesize": {"width": 192, "height": 144, "duration_s": 2.0, "hand_distance_m": 0.33},
            "frames": {"fps": 6.0},
            "fit": {"iterations_all": 30}, "neus": {"iterations": 100}}  # shorter than quick: SLURM is under test
    (work / "tiny.yaml").write_text(yaml.safe_dump(tiny))
    return work


def _snakemake(work, target, profile, *extra, timeout):
    cmd = [str(SNAKEMAKE), target, "-s", str(ROOT / "Snakefile"), "--profile", str(ROOT / "workflow/profiles" / profile),
           *extra, "--configfile", str(ROOT / "config/profiles/quick.yaml"), "tiny.yaml"]
    return subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=timeout)


def test_one_object_to_its_mesh_through_slurm(work):
    target = "results/ycb_orange/neus/vanilla/mesh.ply"
    # the test's only additions to the profile: a first status check after 5 s instead of 40, the good jobs' logs kept
    run = _snakemake(work, target, "slurm-cpu", "--slurm-init-seconds-before-status-checks", "5",
                     "--slurm-keep-successful-logs", timeout=1200)
    out = run.stdout + run.stderr
    assert run.returncode == 0, out[-4000:]
    mesh = trimesh.load(work / target)
    assert len(mesh.faces) > 100

    # Every job went through sbatch: Snakemake's log names each one's SLURM job id and log file.
    submitted = re.findall(r"has been submitted with SLURM jobid (\d+) \(log: (\S+)\)", out)
    jobs = {re.search(r"/rule_(\w+)/", log).group(1): (job_id, Path(log)) for job_id, log in submitted}
    assert set(jobs) == RULES and len(submitted) == len(RULES), out[-4000:]  # each once, none retried
    for rule, (job_id, log) in jobs.items():
        job = _job(job_id)
        assert job["JobState"] == "COMPLETED" and job["ExitCode"] == "0:0", (rule, job)
        assert job["Partition"] == "cpu" and job["WorkDir"] == str(work), (rule, job)
        assert log.is_file() and log.is_relative_to(work / ".snakemake" / "slurm_logs"), log
    # train_neus asked SLURM for no GPU (the CPU profile's gpu: 0) and ran with the rule's one thread.
    neus = _job(jobs["train_neus"][0])
    assert "gpu" not in neus["TRES"] + neus.get("TresPerNode", "") and neus["NumCPUs"] == "1", neus


def test_the_gpu_profile_without_gpus_fails_at_sbatch_and_does_not_hang(work):
    """The GPU profile on this cluster (no GRES): train_neus's sbatch --gpus=1 is refused and Snakemake says so.
    (With --gres in slurm_extra, as the profile once had, the plugin's refusal was lost and the run hung.)"""
    run = _snakemake(work, "results/ycb_orange/neus/camera/checkpoint.pt", "slurm", "--retries", "0",
                     "--slurm-init-seconds-before-status-checks", "5", timeout=300)
    out = run.stdout + run.stderr
    assert run.returncode != 0 and "Error in rule train_neus" in out, out[-4000:]
    assert "SLURM sbatch failed" in out and "Invalid generic resource (gres) specification" in out, out[-4000:]
    assert "-p gpu" in out and "--gpus=1" in out, out[-4000:]
