"""Snakemake adapter for rule extract_frames."""
import sys

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.config import section, FramesConfig
from hhor.frames import extract_video_frames

extract_video_frames(snakemake.input.video, snakemake.input.get("bg"), snakemake.output[0], section(FramesConfig, snakemake.params.frames, "frames"))
