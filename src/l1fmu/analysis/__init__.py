"""Post-processing of simulation results: performance metrics on sampled signals."""
