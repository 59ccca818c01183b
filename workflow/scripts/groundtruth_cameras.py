"""Snakemake adapter for rule groundtruth_cameras."""
import sys

sys.stderr = open(snakemake.log[0], "w")

from hhor.neus.data import write_groundtruth_cameras

write_groundtruth_cameras(snakemake.params.capture_dir, snakemake.input.frames, snakemake.output[0])
