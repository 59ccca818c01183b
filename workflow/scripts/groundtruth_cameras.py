"""Snakemake adapter for rule groundtruth_cameras (the oracle tree's cameras)."""
from pathlib import Path

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import FitConfig, section
from hhor.neus.data import write_groundtruth_cameras

write_groundtruth_cameras(snakemake.input.gt, snakemake.input.frames, snakemake.input.fit, Path(snakemake.output.cameras).parent,
                          section(FitConfig, snakemake.params.fit, "fit").sphere_margin)
