"""The campaign engine: independent tasks on Dask distributed, results streamed to Parquet,
resumable, robust to failing tasks and lost workers.

A :class:`Campaign` is a name, a JSON-able description (``spec``) and :class:`Task` objects, each a
module-level function with picklable arguments and a stable ``key``; the function returns one row
(a dict) or several (a list of dicts).  :func:`run_campaign` runs the tasks not yet done in its
output folder (:mod:`.store`):

* **where** — by default a ``distributed.LocalCluster`` on this machine (one single-threaded worker
  process per core, or ``workers``); ``scheduler="tcp://host:8786"`` runs the same campaign on an
  existing cluster (``dask scheduler`` / ``dask worker``, dask-jobqueue, ...); ``client=`` reuses
  a ``distributed.Client``.  Nothing else changes;
* **streaming** — at most ``window`` tasks are in flight (default 4 per worker thread, so a
  campaign of 10⁶ tasks holds few futures); finished rows are flushed to a new Parquet part every
  ``flush_every`` rows or ``flush_seconds`` seconds, and consolidated into ``<name>.parquet``
  (``.csv`` with ``csv=True``) at the end;
* **resuming** — tasks whose key has rows in the folder are not run again (``retry_errors`` re-runs
  the failed ones);
* **failures** — a task that raises becomes an error row (``error`` = its exception and message);
  a task whose worker dies is re-run by Dask's scheduler on another worker (up to its
  ``allowed-failures``, default 3), then becomes an error row (``KilledWorker``); the campaign goes
  on in both cases;
* **progress** — ``progress(Progress)`` after every finished task (counts, rate, ETA); without a
  callback the engine logs a line every ``log_seconds`` (logger ``thrust_nmpc.campaigns.engine``);
* **Ctrl-C** — the rows computed so far are flushed and consolidated, the pending tasks cancelled,
  and :class:`~thrust_nmpc.errors.RunInterrupted` raised carrying the partial
  :class:`CampaignResult`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import socket
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pandas as pd

from ..checks import integer, number
from ..errors import ParameterError, RunInterrupted
from .store import CampaignStore

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args, **kwargs)`` -> a row (dict) or rows (list of dicts).
    ``fn`` must be importable by the workers (a module-level function of an installed module)."""

    key: str
    fn: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.key, str) or not self.key:
            raise ParameterError(f"task key={self.key!r} must be a non-empty string")
        if not callable(self.fn):
            raise ParameterError(f"task {self.key!r}: fn={self.fn!r} is not callable")


@dataclass(frozen=True, eq=False)
class Campaign:
    """A named set of tasks with unique keys; ``spec`` describes it (JSON-able) and enters the
    fingerprint that guards its output folder."""

    name: str
    tasks: tuple
    spec: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ParameterError(f"campaign name={self.name!r} must be a non-empty string without '/'")
        object.__setattr__(self, "tasks", tuple(self.tasks))
        keys = [t.key for t in self.tasks]
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise ParameterError(f"campaign {self.name!r}: task key {dup!r} is not unique")

    @property
    def keys(self) -> list[str]:
        return [t.key for t in self.tasks]

    @property
    def fingerprint(self) -> str:
        h = hashlib.sha256()
        h.update(json.dumps({"name": self.name, "spec": self.spec}, sort_keys=True, default=str).encode())
        for k in self.keys:
            h.update(k.encode() + b"\0")
        return h.hexdigest()


@dataclass(frozen=True)
class Progress:
    """Where a campaign stands: ``done`` of ``total`` tasks (``reused`` of them from an earlier
    run, ``errors`` error rows among the computed), ``elapsed_s`` of this run, its ``rate``
    (computed tasks per second) and ``eta_s``."""

    done: int
    total: int
    reused: int
    errors: int
    elapsed_s: float

    @property
    def computed(self) -> int:
        return self.done - self.reused

    @property
    def rate(self) -> float:
        return self.computed / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    @property
    def eta_s(self) -> float:
        r = self.rate
        return (self.total - self.done) / r if r > 0 else float("nan")

    def line(self, width: int = 30) -> str:
        """A progress bar: ``[#####.....]  412/10201 (4.0 %)  3 errors  51.2 tasks/s  ETA 3m11s``."""
        frac = self.done / self.total if self.total else 1.0
        n = int(round(width * frac))
        eta = _duration(self.eta_s) if self.done < self.total else "done"
        return (f"[{'#' * n}{'.' * (width - n)}] {self.done}/{self.total} ({100 * frac:.1f} %)"
                + (f", {self.reused} reused" if self.reused else "") + f", {self.errors} error(s), "
                f"{self.rate:.1f} tasks/s, ETA {eta}")


def _duration(s: float) -> str:
    if not s == s or s == float("inf"):
        return "?"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


@dataclass(frozen=True, eq=False)
class CampaignResult:
    """Outcome of :func:`run_campaign`: ``table`` (every row of the folder, task order), the
    ``path`` of the folder, counts, and ``wall_s`` of this run; ``interrupted`` for Ctrl-C."""

    name: str
    path: Path
    table: pd.DataFrame
    total: int
    computed: int
    reused: int
    errors: int
    wall_s: float
    workers: int
    interrupted: bool = False

    @property
    def complete(self) -> bool:
        return not self.interrupted and self.computed + self.reused == self.total


def execute(fn: Callable, args: tuple, kwargs: dict) -> dict:
    """What a worker runs for one task: the rows, or the error; with the time spent and where."""
    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        out = fn(*args, **kwargs)
        rows = [out] if isinstance(out, dict) else list(out)
        if not all(isinstance(r, dict) for r in rows):
            raise TypeError(f"task function {getattr(fn, '__name__', fn)!r} must return a dict or a list of dicts")
        return {"rows": rows, "error": "", "task_s": time.perf_counter() - t0, "worker": worker}
    except Exception as exc:                      # recorded as an error row, never kills the campaign
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        return {"rows": [{}], "error": f"{type(exc).__name__}: {exc}{where}", "task_s": time.perf_counter() - t0,
                "worker": worker}


#: seconds to reach a scheduler given by address and to hear it answer Dask's handshake
PROBE_TIMEOUT_S = 5.0


def check_scheduler_address(scheduler: str) -> tuple[str, str, int]:
    """(protocol, host, port) of a scheduler address (``tcp://host:8786``, ``host:8786``), or a
    :class:`ParameterError` naming what is wrong with it."""
    from ..checks import text
    scheduler = text("scheduler", scheduler)
    from distributed.comm.addressing import parse_address, parse_host_port
    try:
        protocol, loc = parse_address(scheduler.strip())
        if protocol == "inproc":           # a scheduler in this process (LocalCluster(processes=False))
            return protocol, loc, 0
        host, port = parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise ParameterError(f"scheduler={scheduler!r} is not a scheduler address ({exc}); "
                             "expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786") from None
    if protocol not in ("tcp", "tls"):
        raise ParameterError(f"scheduler={scheduler!r}: protocol {protocol!r} is not supported here; "
                             "expected tcp://HOST:PORT (or tls://HOST:PORT)")
    if not host or not (0 < int(port) < 65536):
        raise ParameterError(f"scheduler={scheduler!r}: expected tcp://HOST:PORT with a port in 1..65535")
    return protocol, host, int(port)


def probe_scheduler(scheduler: str, timeout: float | None = None) -> None:
    """Fail fast, with a :class:`ParameterError` saying why, unless a Dask scheduler answers at
    ``scheduler`` within ``timeout`` seconds: a malformed address, a host that does not resolve,
    a closed port (refused at once), or a server that does not answer Dask's handshake (which
    ``distributed.Client`` would wait on past its own connect timeout).  ``timeout``: default
    :data:`PROBE_TIMEOUT_S`."""
    import asyncio
    import socket as _socket
    timeout = PROBE_TIMEOUT_S if timeout is None else number("timeout", timeout, low=0.0, low_open=True)
    protocol, host, port = check_scheduler_address(scheduler)
    if protocol == "inproc":
        return
    try:
        with _socket.create_connection((host, port), timeout=timeout):
            pass
    except _socket.gaierror as exc:
        raise ParameterError(f"scheduler={scheduler!r}: host {host!r} does not resolve ({exc.strerror})") from None
    except ConnectionRefusedError:
        raise ParameterError(f"scheduler={scheduler!r}: connection refused (nothing listens on {host}:{port}; "
                             "start one with `dask scheduler`)") from None
    except (TimeoutError, _socket.timeout):
        raise ParameterError(f"scheduler={scheduler!r}: no answer from {host}:{port} within {timeout:g} s") from None
    except OSError as exc:
        raise ParameterError(f"scheduler={scheduler!r}: cannot connect ({exc.strerror or exc})") from None
    if protocol != "tcp":                  # TLS needs the user's security settings: Client checks it
        return

    async def identity():
        from distributed.comm import connect as comm_connect
        comm = await comm_connect(scheduler.strip(), timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        info = asyncio.run(asyncio.wait_for(identity(), timeout + 1.0))
    except (asyncio.TimeoutError, TimeoutError):
        info = None
    except Exception as exc:               # the peer closed the stream or sent what is not Dask's
        raise ParameterError(f"scheduler={scheduler!r}: {host}:{port} is not a Dask scheduler (it does not "
                             f"speak Dask's protocol: {type(exc).__name__})") from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        what = "did not answer Dask's handshake" if info is None else f"answered as {info.get('type', '?')!r}"
        raise ParameterError(f"scheduler={scheduler!r}: {host}:{port} is not a Dask scheduler ({what} "
                             f"within {timeout:g} s)")


@contextmanager
def _sigint_deferred():
    """A Ctrl-C in the block (main thread) is recorded and raised when the block ends, not
    half-way through it: a cluster is never left half started or half closed (distributed would
    then close it again at exit and fail there with an AssertionError)."""
    import signal
    import threading
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, None)):
        yield
        return
    caught = []
    prev = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, prev)
    if caught:
        raise KeyboardInterrupt("Ctrl-C")


def _close(*closeable) -> None:
    with _sigint_deferred():
        for obj in closeable:
            if obj is not None:
                obj.close()


@contextmanager
def connect(scheduler: str | None = None, workers: int | None = None, client=None):
    """A ``distributed.Client``: ``client`` itself, one connected to ``scheduler`` (checked first
    by :func:`probe_scheduler`: an address where no scheduler answers fails fast), or one on a
    new ``LocalCluster`` with ``workers`` single-threaded worker processes (default: one per
    core); what this function started is closed on exit, Ctrl-C or not."""
    if client is not None:
        yield client
        return
    if scheduler is not None:
        probe_scheduler(scheduler)
    from distributed import Client, LocalCluster
    if scheduler is not None:
        if workers is not None:
            log.warning("workers=%s is ignored with scheduler=%s: the cluster has its own workers", workers, scheduler)
        try:
            c = Client(scheduler.strip(), timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ParameterError(f"scheduler={scheduler!r}: cannot connect ({exc})") from None
        try:
            yield c
        finally:
            _close(c)
        return
    n = check_workers(integer("workers", workers if workers is not None else (os.cpu_count() or 1), low=1))
    cluster = c = None
    try:
        with _sigint_deferred():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                   silence_logs=logging.CRITICAL, preload=[WORKER_PRELOAD])
            c = Client(cluster)
        yield c
    finally:
        _close(c, cluster)


#: imported by each worker process: it leaves Ctrl-C to the command (module doc there)
WORKER_PRELOAD = "thrust_nmpc.campaigns.worker_signals"
#: memory one LocalCluster worker process takes when it has imported the package and a solver
#: (measured: 150-250 MB resident each); more workers than fit are refused
WORKER_BYTES = 200 * 2**20


def check_workers(n: int) -> int:
    """``n`` LocalCluster worker processes, refused when they would not fit in memory."""
    from ..checks import memory_request
    return memory_request("workers", n, WORKER_BYTES, share=0.9, what="worker processes")


def _threads(client) -> int:
    try:
        info = client.scheduler_info()["workers"]
        return max(1, sum(w.get("nthreads", 1) for w in info.values()))
    except Exception:   # a scheduler that cannot say: one thread
        return 1


def run_campaign(campaign: Campaign, out: str | Path, *, scheduler: str | None = None, workers: int | None = None,
                 client=None, csv: bool = False, progress: Callable[[Progress], None] | None = None,
                 retry_errors: bool = False, restart: bool = False, window: int | None = None,
                 flush_every: int = 500, flush_seconds: float = 5.0, log_seconds: float = 10.0) -> CampaignResult:
    """Run ``campaign`` into the folder ``out`` (module doc)."""
    if not isinstance(campaign, Campaign):
        raise ParameterError(f"campaign={campaign!r} must be a Campaign")
    if window is not None:
        window = integer("window", window, low=1)
    store = CampaignStore(out, campaign.name, campaign.fingerprint, campaign.spec, len(campaign.tasks), restart)
    done = store.done_keys(retry_errors) & set(campaign.keys)
    todo = [t for t in campaign.tasks if t.key not in done]
    total, reused = len(campaign.tasks), len(done)
    t0 = time.perf_counter()
    state = {"computed": 0, "errors": 0, "workers": 0}

    def finish(interrupted: bool) -> CampaignResult:
        table = store.consolidate(campaign.keys, csv)
        return CampaignResult(campaign.name, store.path, table, total, state["computed"], reused, state["errors"],
                              time.perf_counter() - t0, state["workers"], interrupted)

    if not todo:
        log.info("campaign %s: all %d tasks already done in %s", campaign.name, total, store.path)
        return finish(False)
    buffer: list[dict] = []
    last_flush = last_log = time.perf_counter()
    fp = campaign.fingerprint[:12]
    pending: dict = {}
    try:
        with connect(scheduler, workers, client) as c:
            from distributed import as_completed
            state["workers"] = len(c.scheduler_info()["workers"])
            limit = window or 4 * _threads(c)
            queue = iter(todo)

            def submit(task: Task):
                f = c.submit(execute, task.fn, task.args, task.kwargs, key=f"thrust-nmpc-{fp}-{task.key}", pure=False)
                pending[f.key] = task
                return f

            first = [submit(t) for _, t in zip(range(limit), queue)]
            ac = as_completed(first)
            for fut in ac:
                task = pending.pop(fut.key)
                try:
                    res = fut.result()
                except Exception as exc:          # e.g. KilledWorker after repeated worker losses
                    res = {"rows": [{}], "error": f"{type(exc).__name__}: {exc}", "task_s": float("nan"), "worker": ""}
                fut.release()
                if res["error"]:
                    state["errors"] += 1
                meta = {"task": task.key, "error": res["error"], "task_s": res["task_s"], "worker": res["worker"]}
                buffer.extend({**meta, **row} for row in res["rows"])
                state["computed"] += 1
                nxt = next(queue, None)
                if nxt is not None:
                    ac.add(submit(nxt))
                now = time.perf_counter()
                if len(buffer) >= flush_every or now - last_flush >= flush_seconds:
                    store.flush(buffer)
                    buffer, last_flush = [], now
                p = Progress(reused + state["computed"], total, reused, state["errors"], now - t0)
                if progress is not None:
                    progress(p)
                elif now - last_log >= log_seconds:
                    log.info("campaign %s: %s", campaign.name, p.line())
                    last_log = now
            store.flush(buffer)
            buffer = []
    except KeyboardInterrupt:
        store.flush(buffer)
        result = finish(True)
        raise RunInterrupted(f"campaign {campaign.name}: {result.computed + reused} of {total} tasks done, "
                             f"kept in {store.path}", result) from None
    return finish(False)
