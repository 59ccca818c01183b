"""Snakemake adapter for rule make_masks."""
import sys
from pathlib import Path

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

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
