"""Snakemake adapter for rule groundtruth_cameras."""
import sys
from pathlib import Path

sys.stderr = open(snakemake.log[0], "w")

from hhor.neus.data import write_groundtruth_cameras

write_groundtruth_cameras(snakemake.params.capture_dir, snakemake.input.frames, Path(snakemake.output.cameras).parent)
