"""Snakemake adapter for rule fill_mesh."""
import sys

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.config import PostConfig, section
from hhor.post import fill_mesh

fill_mesh(snakemake.input[0], snakemake.output.mesh, snakemake.output.preview, section(PostConfig, snakemake.params.post, "post"))
