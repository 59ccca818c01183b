"""Snakemake adapter for rule fit_hand."""
import sys
from pathlib import Path

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

import torch

from hhor.config import FitConfig, HandConfig, KeypointsConfig, MasksConfig, section
from hhor.hand.stage import fit_hand

torch.set_num_threads(snakemake.threads)
fit_hand(
    snakemake.input.keypoints,
    snakemake.input.frames,
    Path(snakemake.output.fit).parent,
    section(FitConfig, snakemake.params.fit, "fit"),
    section(HandConfig, snakemake.params.hand, "hand"),
    section(KeypointsConfig, snakemake.params.keypoints, "keypoints").min_detected_fraction,
    section(MasksConfig, snakemake.params.masks, "masks"),
)
