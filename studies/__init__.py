"""Experiments, sweeps and figures that reproduce the paper and go past it."""
