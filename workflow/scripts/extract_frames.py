"""Snakemake adapter for rule extract_frames."""
import sys

sys.stderr = open(snakemake.log[0], "w")

from hhor.config import section, FramesConfig
from hhor.frames import extract_frames

extract_frames(snakemake.params.capture_dir, snakemake.output[0], section(FramesConfig, snakemake.params.frames, "frames"))
