"""What the command-line tests share: running a command in-process (no traceback allowed), in a
subprocess (real signals, memory limits), scenario files written for a test, and the fixtures that
keep such tests short (no figures) and able to see Ctrl-C."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from thrust_nmpc.cli import main

ROOT = Path(__file__).resolve().parents[1]


def cli(capsys, *argv, entry=main):
    """(exit code, stdout, stderr) of a command run in-process; argparse's exits included.  No
    command may print a traceback."""
    try:
        rc = entry([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, err[-3000:]
    return rc, out, err


def sigint_default() -> None:
    """preexec_fn of a subprocess that must see Ctrl-C: SIGINT back to its default disposition."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def own_group_sigint_default() -> None:
    """preexec_fn: a process group of its own (a terminal's Ctrl-C reaches the whole group: send it
    with os.killpg) and SIGINT at its default disposition."""
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def limited_memory(limit_bytes: int):
    """preexec_fn: the address space of the subprocess limited to ``limit_bytes`` (``ulimit -v``)."""
    def apply():
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))
    return apply


def run_subprocess(*argv, timeout: float = 120, preexec_fn=None, env=None) -> subprocess.CompletedProcess:
    """``python -m thrust_nmpc.cli ARGV`` in a subprocess (text output)."""
    return subprocess.run([sys.executable, "-m", "thrust_nmpc.cli", *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=preexec_fn, env=env, cwd=ROOT)


def scenario_file(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture
def no_figures(monkeypatch):
    """Figures 3-9 (drawn in test_cli_run's writes-its-outputs test and test_experiment) are most of
    a short run's time: not drawn."""
    import thrust_nmpc.reports.figures as figures
    for name in ("fig3_phase", "fig4_positions", "fig5_inputs", "fig6_compute"):
        monkeypatch.setattr(figures, name, lambda *a, **k: None)


@pytest.fixture
def sigint_is_not_ignored():
    """A suite started in the background of a non-interactive shell (``make test &``, ``nohup``)
    inherits SIGINT ignored, so Python installs no KeyboardInterrupt handler: the Ctrl-C tests
    restore Python's own handler for their duration (and their subprocesses reset it)."""
    prev = signal.getsignal(signal.SIGINT)
    if prev == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    if prev == signal.SIG_IGN:
        signal.signal(signal.SIGINT, prev)


# ---------------------------------------------------------------- loopback servers (scheduler-address tests)
def closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class SilentServer:
    """A loopback TCP server that accepts connections and never answers (``send`` bytes: answers
    them instead of Dask's handshake)."""

    def __init__(self, send: bytes = b""):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.send, self.stop, self.conns = send, threading.Event(), []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                c, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(c)
            if self.send:
                try:
                    c.sendall(self.send)
                except OSError:
                    pass

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        for c in self.conns:
            c.close()
        self.sock.close()
