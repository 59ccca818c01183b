"""Snakemake adapter for rule extract_mesh."""
import sys

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.config import NeusConfig, section
from hhor.neus.mesh import mesh_from_checkpoint

mesh_from_checkpoint(snakemake.input.checkpoint, snakemake.output[0], section(NeusConfig, snakemake.params.neus, "neus"),
                     frames_dir=snakemake.input.frames, semantics=snakemake.input.semantics, cameras=snakemake.input.cameras)
