"""Snakemake adapter for rule groundtruth_cameras (the oracle tree's cameras)."""
import sys
from pathlib import Path

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.config import FitConfig, section
from hhor.neus.data import write_groundtruth_cameras

write_groundtruth_cameras(snakemake.input.gt, snakemake.input.frames, snakemake.input.fit, Path(snakemake.output.cameras).parent,
                          section(FitConfig, snakemake.params.fit, "fit").sphere_margin)
