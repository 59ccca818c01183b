"""Snakemake adapter for rule fit_hand."""
from pathlib import Path

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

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
