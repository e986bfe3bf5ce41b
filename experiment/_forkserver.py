"""Imported by the Dask workers' fork server only (experiment.cluster): on its way out (its
client has closed) it waits for the workers it forked, so that none is left a zombie for the
system's init to reap."""

import atexit
import os
import time


@atexit.register
def _reap(timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            time.sleep(0.05)
