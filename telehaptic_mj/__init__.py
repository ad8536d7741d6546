"""telehaptic-mj: a MuJoCo simulator of a two-device telehaptic training system."""

import os

# Nothing here renders with MuJoCo's OpenGL (the viewer is Rerun's), and without a display
# the GL probe only costs start-up time (loading GLFW) and prints a warning. Set before
# any module of the package imports mujoco; a user's own MUJOCO_GL wins.
os.environ.setdefault("MUJOCO_GL", "disable")

__version__ = "0.1.0"
