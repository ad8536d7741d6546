"""A stand-in for the sweep's progress bar, shared by the sweep tests (in process and on a
cluster): it interrupts the sweep as Ctrl-C would, once the first point is done."""

from __future__ import annotations


class InterruptAfterFirst:
    def __init__(self, enabled: bool = True, stream=None) -> None:  # noqa: ANN001
        pass

    def update(self, label: str, done: int, total: int) -> None:
        if done >= 1:
            raise KeyboardInterrupt

    def close(self) -> None:
        pass
