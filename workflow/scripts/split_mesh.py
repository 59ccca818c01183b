"""Snakemake adapter for rule split_mesh."""

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import PostConfig, section
from hhor.post import split_mesh

split_mesh(snakemake.input[0], snakemake.output.mesh, snakemake.output.preview, section(PostConfig, snakemake.params.post, "post"))
