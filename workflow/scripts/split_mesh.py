"""Snakemake adapter for rule split_mesh."""
import sys

sys.stderr = open(snakemake.log[0], "w")

from hhor.config import PostConfig, section
from hhor.post import split_mesh

split_mesh(snakemake.input[0], snakemake.output.mesh, snakemake.output.preview, section(PostConfig, snakemake.params.post, "post"))
