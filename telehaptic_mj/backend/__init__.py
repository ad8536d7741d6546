"""What the compiled loop stands on: numba's decorators, deferred (:mod:`.jit`), MuJoCo's C
batch bound through ctypes (:mod:`.cbatch`) and the ahead-of-time build (:mod:`.aot`).
Imports nothing of the package but the ground floor."""
