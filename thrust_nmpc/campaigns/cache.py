"""Objects a worker process keeps between tasks: what a task would otherwise rebuild from its
data every time (a compiled solver, a controller whose set-up compiles one).

A task stays a pure function of its arguments: the cache is keyed by a digest of the pickled data
the object is built from, so a task gets an object equal to the one it would build, and a worker
that starts afresh (or another machine) builds its own.  At most ``size`` objects per kind are
kept (the most recently used), so memory stays bounded when a worker runs tasks of several
campaigns."""

from __future__ import annotations

import hashlib
import pickle
from collections import OrderedDict
from typing import Callable

_CACHE: dict[str, OrderedDict] = {}


def worker_cached(kind: str, data, build: Callable[[], object], size: int = 2):
    """The object ``build()`` makes from ``data`` (picklable), built once per process and ``kind``
    while it stays among the ``size`` most recently used."""
    key = hashlib.sha256(pickle.dumps(data, protocol=4)).hexdigest()
    store = _CACHE.setdefault(kind, OrderedDict())
    if key in store:
        store.move_to_end(key)
        return store[key]
    obj = build()
    store[key] = obj
    while len(store) > size:
        store.popitem(last=False)
    return obj


def clear() -> None:
    """Forget every cached object (tests)."""
    _CACHE.clear()


def cached_controller(scenario):
    """The controller of ``scenario`` (its design, settings and state constraints), built once per
    process (``run_closed_loop(..., controller=)`` resets it before each run, which then equals
    the run of a new controller); None for u_loc alone (nothing to compile)."""
    if scenario.settings.law == "local":
        return None
    from ..nmpc.controller import Controller
    return worker_cached("controller", (scenario.design, scenario.settings, scenario.state_constraints),
                         lambda: Controller(scenario.design, scenario.settings,
                                            state_constraints=scenario.state_constraints))
