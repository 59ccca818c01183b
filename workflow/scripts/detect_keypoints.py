"""Snakemake adapter for rule detect_keypoints."""
import sys
from pathlib import Path

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.config import HandConfig, KeypointsConfig, section
from hhor.hand.keypoints import detect_keypoints

detect_keypoints(
    snakemake.input.frames,
    Path(snakemake.output.keypoints).parent,
    section(KeypointsConfig, snakemake.params.keypoints, "keypoints"),
    section(HandConfig, snakemake.params.hand, "hand").side,
)
