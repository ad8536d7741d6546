"""Simulators of their own beside the loop: the Z-width atlas, the simulated user study and
the closed-form plants that replay a run. Imports :mod:`telehaptic_mj.engine` and below."""
