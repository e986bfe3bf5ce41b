"""Independent jobs on Dask: a LocalCluster of worker processes by default, or a running
scheduler (``tcp://HOST:PORT``, started with ``dask scheduler`` and ``dask worker``)."""

import contextlib
import logging
import os


__all__ = ["dask_client"]


@contextlib.contextmanager
def dask_client(scheduler=None, workers=None):
    """A ``distributed.Client``: on ``scheduler`` if given, else on a LocalCluster of
    ``workers`` single-threaded processes (default: up to two, one a core). The workers
    of a remote cluster need this project installed (``pip install -e .``) where they run;
    each compiles its own Verilator model once, into its own ``build/verilator``."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise ValueError("--workers sets the size of a local cluster; a scheduler has its own workers")
        with Client(scheduler, timeout="20s") as client:
            yield client
        return
    workers = workers or min(2, os.cpu_count() or 1)
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"the number of workers must be a positive integer, not {workers!r}")
    # A job's error reaches the caller as an exception from its future; the cluster's own
    # log lines are silenced (leaving early, on bad input, makes the scheduler log the
    # closed connection to its client as CRITICAL). Its HTTP server takes a free port (two
    # clusters at once on one machine, as in the tests).
    # Dask's workers start with MALLOC_TRIM_THRESHOLD_ set, which turns off glibc's
    # adaptive mmap threshold: every large array is then mapped and faulted in afresh, and
    # the physics synthesis (large temporary arrays) takes 1.5 times as long (a --full
    # configuration: 8.7 s against 5.7 s, most of it system time). Left unset here.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                         silence_logs=logging.CRITICAL + 1) as cluster, Client(cluster) as client:
        yield client
