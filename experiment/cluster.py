"""Independent jobs on Dask: a LocalCluster of worker processes by default, or a running
scheduler (``tcp://HOST:PORT``, started with ``dask scheduler`` and ``dask worker``)."""

import asyncio
import contextlib
import logging
import multiprocessing.forkserver
import multiprocessing.resource_tracker
import os
import signal
import socket
import struct
import threading


__all__ = ["dask_client"]


#: How long a scheduler has to send its handshake, and to have a worker, seconds.
HANDSHAKE_S = 10.0
WORKER_WAIT_S = 60.0


def _check_scheduler(address, timeout_s):
    """Refuse, in one line, an address where no Dask scheduler answers: a Dask scheduler
    sends its handshake (an 8-byte little-endian length, then a small msgpack message)
    as soon as it is connected to; a dashboard or any HTTP server waits for a request (the
    Client then hangs), another service sends a banner (that Dask reads as a length of
    exabytes: "Unable to allocate 3.07 EiB"). Only tcp:// (or bare HOST:PORT) addresses
    are probed."""
    scheme, _, rest = address.rpartition("://")
    if scheme not in ("", "tcp"):
        return
    host, _, port = rest.rpartition(":")
    try:
        port = int(port)
    except ValueError:
        raise ValueError(f"--scheduler must be tcp://HOST:PORT, not {address!r}") from None
    try:
        with socket.create_connection((host.strip("[]"), port), timeout=timeout_s) as sock:
            sock.settimeout(timeout_s)
            head = b""
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.timeout:
        raise ValueError(f"{address} is not a Dask scheduler: it sent no handshake in {timeout_s:g} s (a dashboard "
                         f"or web server? the scheduler's own port is printed by 'dask scheduler', 8786 by "
                         f"default)") from None
    except OSError as error:
        raise ValueError(f"cannot connect to the scheduler {address}: {error.strerror or error}") from None
    if len(head) < 8 or struct.unpack("<Q", head)[0] > 1 << 20:
        raise ValueError(f"{address} is not a Dask scheduler: its first bytes {head[:8]!r} are no Dask handshake")


def dask_setup(worker):
    """A local worker's preload: Ctrl-C is for the process that started the cluster."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def dask_client(scheduler=None, workers=None, *, handshake_s=HANDSHAKE_S, worker_wait_s=WORKER_WAIT_S):
    """A ``distributed.Client``: on ``scheduler`` if given, else on a LocalCluster of
    ``workers`` single-threaded processes (default: up to two, one a core). The workers
    of a remote cluster need this project installed (``pip install -e .``) where they run;
    each compiles its own Verilator model once, into its own ``build/verilator``.

    Raises
    ------
    ValueError
        If no Dask scheduler answers at ``scheduler`` within ``handshake_s``, or it has no
        worker within ``worker_wait_s`` (the jobs would wait for one forever)."""
    import dask
    from distributed import Client, LocalCluster
    from distributed.utils import get_mp_context

    if scheduler is not None:
        if workers is not None:
            raise ValueError("--workers sets the size of a local cluster; a scheduler has its own workers")
        _check_scheduler(scheduler, handshake_s)
        with Client(scheduler, timeout=f"{handshake_s}s") as client:
            try:
                client.wait_for_workers(1, timeout=worker_wait_s)
            except (TimeoutError, asyncio.TimeoutError):
                raise ValueError(f"the scheduler {scheduler} has no worker (waited {worker_wait_s:g} s): start one "
                                 f"with 'dask worker {scheduler}'") from None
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
    # Ctrl-C: the terminal sends SIGINT to every process of the group. The workers ignore
    # it from their first instruction: they are forked by a fork server started with SIGINT
    # ignored (a disposition survives exec, and Python started with SIGINT ignored installs
    # no KeyboardInterrupt; the fork server's children keep its disposition), so a worker
    # interrupted while it starts is as quiet as one at work (dask_setup, their preload).
    # Only this process hears it and leaves (closing the cluster: no orphans) with one line
    # (build.py). During the cluster's start it is noted and raised once the cluster stands,
    # not into its half-made state.
    main = threading.current_thread() is threading.main_thread()
    interrupted = []
    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver",
                          "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        if main:
            # Ignored (lost) only while the fork server is started: milliseconds.
            handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                context = get_mp_context()                  # sets distributed's preloads
                preload = multiprocessing.forkserver._forkserver._preload_modules
                if "experiment._forkserver" not in preload:    # and the reaper
                    context.set_forkserver_preload(preload + ["experiment._forkserver"])
                multiprocessing.forkserver.ensure_running()
            finally:
                signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
        try:
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                              silence_logs=logging.CRITICAL + 1, preload=[__name__]) as cluster, \
                    Client(cluster) as client:
                try:
                    if main:
                        main = False
                        signal.signal(signal.SIGINT, handler)
                        if interrupted:
                            raise KeyboardInterrupt
                    yield client
                except KeyboardInterrupt:
                    # The scheduler's tasks cut short by the close (a scatter in flight)
                    # end in exceptions nobody retrieves, which asyncio logs, tracebacks
                    # and all, when they are collected: the process is leaving anyway.
                    logging.getLogger("asyncio").setLevel(logging.CRITICAL + 1)
                    raise
        finally:
            if main:
                signal.signal(signal.SIGINT, handler)
            # The fork server, its workers and the resource tracker the fork server started
            # end with the cluster, waited for (none is left a zombie for init to reap:
            # experiment/_forkserver.py).
            multiprocessing.forkserver._forkserver._stop()
            multiprocessing.resource_tracker._resource_tracker._stop()
