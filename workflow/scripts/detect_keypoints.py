"""Snakemake adapter for rule detect_keypoints."""
from pathlib import Path

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import HandConfig, KeypointsConfig, section
from hhor.hand.keypoints import detect_keypoints

detect_keypoints(
    snakemake.input.frames,
    Path(snakemake.output.keypoints).parent,
    section(KeypointsConfig, snakemake.params.keypoints, "keypoints"),
    section(HandConfig, snakemake.params.hand, "hand").side,
)
