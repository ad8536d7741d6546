"""telehaptic-mj: a MuJoCo simulator of a two-device telehaptic training system."""

__version__ = "0.1.0"
