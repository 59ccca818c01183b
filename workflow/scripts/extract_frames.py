"""Snakemake adapter for rule extract_frames."""

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import section, FramesConfig
from hhor.frames import extract_video_frames

extract_video_frames(snakemake.input.video, snakemake.input.get("bg"), snakemake.output[0], section(FramesConfig, snakemake.params.frames, "frames"))
