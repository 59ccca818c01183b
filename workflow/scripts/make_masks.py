"""Snakemake adapter for rule make_masks."""
from pathlib import Path

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import HandConfig, MasksConfig, section
from hhor.masks.io import make_masks

make_masks(
    snakemake.input.frames,
    Path(snakemake.output.info).parent,
    section(MasksConfig, snakemake.params.masks, "masks"),
    fit_path=snakemake.input.get("fit"),
    semantic=snakemake.input.get("semantic"),
    hand_cfg=section(HandConfig, snakemake.params.hand, "hand"),
)
