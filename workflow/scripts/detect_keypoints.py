"""Snakemake adapter for rule detect_keypoints."""
import sys
from pathlib import Path

sys.stderr = open(snakemake.log[0], "w")

from hhor.config import HandConfig, KeypointsConfig, section
from hhor.hand.keypoints import detect_keypoints

detect_keypoints(
    snakemake.input.frames,
    Path(snakemake.output.keypoints).parent,
    section(KeypointsConfig, snakemake.params.keypoints, "keypoints"),
    section(HandConfig, snakemake.params.hand, "hand").side,
)
