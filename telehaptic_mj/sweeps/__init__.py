"""Sweeps: ranges of options, the grid of runs they make, stepping the grid in batches on
one machine or a cluster. Imports :mod:`telehaptic_mj.experiments` and below."""
