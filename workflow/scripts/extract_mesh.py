"""Snakemake adapter for rule extract_mesh."""

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import NeusConfig, section
from hhor.neus.mesh import mesh_from_checkpoint

mesh_from_checkpoint(snakemake.input.checkpoint, snakemake.output[0], section(NeusConfig, snakemake.params.neus, "neus"),
                     frames_dir=snakemake.input.frames, semantics=snakemake.input.semantics, cameras=snakemake.input.cameras)
