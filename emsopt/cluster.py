"""Dask for emsopt's parallel runs (sweep, family, the bound by blocks): a client on a given
scheduler, or on a local cluster of worker processes bound to the loopback interface."""

from __future__ import annotations

import contextlib
import logging

from .errors import InvalidParameterError


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2, what: str = "emsopt"):
    """A ``dask.distributed.Client``: on ``scheduler`` (an address such as
    tcp://10.0.0.5:8786) or, without one, on a local cluster of ``workers`` processes of one
    thread each, on 127.0.0.1 only (the scheduler's HTTP routes on a free port, no dashboard).
    Closed quietly on exit. ``what`` names the caller in the error where the scheduler cannot
    be reached (InvalidParameterError)."""
    from dask.distributed import Client, LocalCluster

    from .sweep import MAX_WORKERS

    if not scheduler and (isinstance(workers, bool) or not isinstance(workers, int)
                          or not 1 <= workers <= MAX_WORKERS):  # fmt: skip
        raise InvalidParameterError(
            f"{what}: workers={workers!r}; valid: 1 to {MAX_WORKERS} local processes"
        )
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InvalidParameterError(
                f"{what}: cannot reach the Dask scheduler at '{scheduler}' ({exc})"
            ) from None
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=50,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})  # fmt: skip
        client = Client(cluster)
    try:
        yield client
    finally:
        # a worker's connection closing while the cluster shuts down is logged by distributed
        # as an error with its traceback (CommClosedError): not the user's concern, and every
        # result is already back, so the shutdown is quiet
        log = logging.getLogger("distributed")
        level = log.level
        log.setLevel(logging.CRITICAL)
        try:
            client.close()
            if cluster is not None:
                cluster.close()
        finally:
            log.setLevel(level)
