"""Snakemake adapter for rule fill_mesh."""
import sys

sys.stderr = open(snakemake.log[0], "w")

from hhor.config import PostConfig, section
from hhor.post import fill_mesh

fill_mesh(snakemake.input[0], snakemake.output.mesh, snakemake.output.preview, section(PostConfig, snakemake.params.post, "post"))
