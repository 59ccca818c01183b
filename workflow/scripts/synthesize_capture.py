"""Snakemake adapter for rule synthesize_capture."""
import sys
from pathlib import Path

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.capture.synthesize import synthesize_capture
from hhor.config import HandConfig, SynthesizeConfig, section

synthesize_capture(
    snakemake.params.source,
    Path(snakemake.output.video).parent,
    section(SynthesizeConfig, snakemake.params.synthesize, "synthesize"),
    section(HandConfig, snakemake.params.hand, "hand"),
)
