"""A sweep's batches on a Ray cluster (the optional extra ``pip install '.[cluster]'``).

* :class:`RayBackend` — the :class:`telehaptic_mj.sweeps.sweep.Backend` that runs each batch
  as a Ray task, on a local instance it starts (``"local"``) or on a running cluster
  (``HOST:PORT``, the address ``ray start --head`` prints);
* :func:`ray_available` — whether the extra is installed.

Every node must have the same version of this package (and its dependencies) installed:
a task runs :func:`telehaptic_mj.sweeps.sweep.run_batch` in the node's own Python, and a curve
file is read from the same path on every node. Ray is imported only here, on use.
"""

from __future__ import annotations

import importlib.util
import logging
import socket
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from telehaptic_mj.errors import OptionError

LOCAL = "local"
"""The address that starts a Ray instance on this machine for the sweep alone."""


def ray_available() -> bool:
    """Whether Ray can be imported (the ``cluster`` extra)."""
    return importlib.util.find_spec("ray") is not None


CONNECT_TIMEOUT = 5.0
"""[s] How long the head's address may take to answer before the sweep gives up (Ray
itself would retry for minutes, printing a warning every few seconds)."""


def check_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` of a running Ray head, checked to answer (raises :class:`OptionError`
    with one line otherwise)."""
    host, sep, port_text = address.rpartition(":")
    where = f"--cluster {address}"
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise OptionError(
            f"{where}: expected HOST:PORT of a Ray head (ray start --head prints it, port "
            f"6379 by default) or '{LOCAL}'")
    port = int(port_text)
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise OptionError(
            f"{where}: no Ray head answers there ({reason}); start one with ray start "
            "--head") from None
    return host, port


class RayBackend:
    """Batches as Ray tasks, one CPU each; ``workers`` is the cluster's CPU count.

    ``address`` :data:`LOCAL` starts a private instance with ``jobs`` CPUs (None: all of
    this machine's) and stops it afterwards; any other address joins that cluster
    (``ray.init(address=...)``) and leaves it running.
    """

    def __init__(self, address: str, jobs: int | None = None) -> None:
        if address != LOCAL:
            check_address(address)
        if not ray_available():
            raise OptionError(
                "--cluster: Ray is not installed; install the extra: pip install "
                "'telehaptic-mj[cluster]' (or '.[cluster]' from the source folder)")
        import ray

        self.ray = ray
        # Ray's own notices (token set-up, start-up) would add lines to the command's
        # output; its errors still come out as exceptions.
        logging.getLogger("ray").setLevel(logging.ERROR)
        kwargs: dict[str, Any] = dict(
            include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            if address == LOCAL:
                ray.init(num_cpus=jobs, **kwargs)
            else:
                ray.init(address=address, **kwargs)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            message = " ".join(str(exc).split())
            raise OptionError(f"--cluster {address}: cannot join the cluster ({message})") from None
        self.workers = max(int(ray.cluster_resources().get("CPU", 1)), 1)
        self._pending: list[Any] = []

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        """Yield (task index, result or the exception that ended the task) as tasks finish."""
        ray = self.ray
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        refs = {remote.remote(*task): k for k, task in enumerate(tasks)}
        self._pending = list(refs)
        while self._pending:
            ready, self._pending = ray.wait(self._pending, num_returns=1)
            for ref in ready:
                try:
                    out = ray.get(ref)
                except ray.exceptions.RayError as exc:  # a task or its worker died
                    out = exc
                yield refs[ref], out
        self.stop()

    def stop(self) -> None:
        """Cancel the tasks still running and leave the cluster (a local one stops)."""
        ray = self.ray
        for ref in self._pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - a task that just finished cannot be cancelled
                pass
        self._pending = []
        if ray.is_initialized():
            ray.shutdown()
