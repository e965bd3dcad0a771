"""Imported by every worker process of the LocalCluster a campaign starts (its Dask ``preload``):
from then on the worker ignores SIGINT.  A Ctrl-C in the terminal reaches the whole process
group; it is the command's to handle (it stops, keeps what was computed and shuts the cluster
down), not each worker's (which would die printing a KeyboardInterrupt traceback)."""

import signal
import threading

if threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def dask_setup(worker) -> None:       # Dask calls it after the import; nothing more to do
    return None
