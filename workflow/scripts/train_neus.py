"""Snakemake adapter for rule train_neus."""
import sys

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from pathlib import Path

from hhor.config import NeusConfig, section
from hhor.neus.stage import train_variant

train_variant(snakemake.input.frames, Path(snakemake.input.cameras).parent, snakemake.input.semantics, Path(snakemake.output.checkpoint).parent,
              snakemake.wildcards.variant, section(NeusConfig, snakemake.params.neus, "neus"), threads=snakemake.threads)
