"""Snakemake adapter for rule fill_mesh."""

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import PostConfig, section
from hhor.post import fill_mesh

fill_mesh(snakemake.input[0], snakemake.output.mesh, snakemake.output.preview, section(PostConfig, snakemake.params.post, "post"))
