"""Snakemake adapter for rule extract_frames."""
import sys

sys.stderr = open(snakemake.log[0], "w")

from hhor.config import section, FramesConfig
from hhor.frames import extract_video_frames

extract_video_frames(snakemake.input.video, snakemake.input.get("bg"), snakemake.output[0], section(FramesConfig, snakemake.params.frames, "frames"))
