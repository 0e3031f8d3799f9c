"""Performance metrics of recorded signals and their evaluation on a run (below ``cosim``)."""
