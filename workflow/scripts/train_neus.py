"""Snakemake adapter for rule train_neus."""
import sys

sys.stderr = open(snakemake.log[0], "w")

from pathlib import Path

from hhor.config import NeusConfig, section
from hhor.neus.trainer import train_variant

train_variant(snakemake.input.frames, Path(snakemake.input.cameras).parent, snakemake.input.semantics, Path(snakemake.output.checkpoint).parent,
              snakemake.wildcards.variant, section(NeusConfig, snakemake.params.neus, "neus"), threads=snakemake.threads)
