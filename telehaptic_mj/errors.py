"""The project's exceptions: one base class, one subclass per kind of failure.

The CLI maps each to an exit code (:data:`EXIT_CODES`) and prints its message as one line.
"""

from __future__ import annotations


class TelehapticError(Exception):
    """Base class of every error this package raises on purpose."""

    exit_code: int = 1


class InputError(TelehapticError):
    """Something the user gave is wrong: a file, a field, an option. Exit code 2."""

    exit_code = 2


class CurveFileError(InputError):
    """A curve file is missing, unreadable, or has a wrong field.

    The message names the file, the field and what is wrong.
    """

    def __init__(self, path: object, field: str, problem: str) -> None:
        self.path = str(path)
        self.field = field
        self.problem = problem
        super().__init__(f"{self.path}: field '{field}': {problem}")


class OptionError(InputError):
    """A command-line option or run parameter is out of range."""


class ModelError(TelehapticError):
    """A device or scene model cannot be built (a broken asset). Exit code 1."""


class SimulationUnstable(TelehapticError):
    """A run went unstable; the message names the step and the quantity. Exit code 3."""

    exit_code = 3

    def __init__(self, step: int, quantity: str, detail: str) -> None:
        self.step = step
        self.quantity = quantity
        super().__init__(f"unstable at step {step}: {quantity} {detail}")


class PeerLost(TelehapticError):
    """The other side of a networked link went silent or refused it. Exit code 3."""

    exit_code = 3


class HandshakeRefused(InputError):
    """The two sides of a link were started with different configurations. Exit code 2."""
