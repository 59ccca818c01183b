"""Snakemake adapter for rule train_neus."""

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from pathlib import Path

from hhor.config import NeusConfig, section
from hhor.neus.stage import train_variant

train_variant(snakemake.input.frames, Path(snakemake.input.cameras).parent, snakemake.input.semantics, Path(snakemake.output.checkpoint).parent,
              snakemake.wildcards.variant, section(NeusConfig, snakemake.params.neus, "neus"), threads=snakemake.threads)
