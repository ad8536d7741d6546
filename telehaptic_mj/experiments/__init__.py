"""Experiments on the engine: the thesis's cases, the stiffness probe, the plausibility
checks, running cases and collecting their results, and the loop built ahead of time for
them. Imports :mod:`telehaptic_mj.engine` and below."""
