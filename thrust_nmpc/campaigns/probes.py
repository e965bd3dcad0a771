"""Tasks that exercise the engine itself: measure its per-task overhead (:func:`sleep_task`) and
test its handling of failures and lost workers.  They compute nothing of the paper."""

from __future__ import annotations

import os
import time


def sleep_task(i: int, seconds: float = 0.0) -> dict:
    """Wait ``seconds`` (0: return at once) and say which process ran task ``i``."""
    if seconds > 0:
        time.sleep(seconds)
    return {"i": int(i), "pid": os.getpid(), "square": int(i) * int(i)}


def failing_task(i: int, fail_every: int = 3) -> dict:
    """Raise ``ValueError`` for every ``fail_every``-th ``i``; otherwise a row."""
    if i % fail_every == 0:
        raise ValueError(f"task {i} fails on purpose")
    return {"i": int(i), "square": int(i) * int(i)}
