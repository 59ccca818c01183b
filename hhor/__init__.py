"""hhor: reconstruct a hand-held object from one monocular RGB video.

Compute library of the Snakemake pipeline (see the project README). It never imports snakemake;
every stage is a plain function callable from Python or from the ``hhor`` command line.
"""

__version__ = "0.1.0"
