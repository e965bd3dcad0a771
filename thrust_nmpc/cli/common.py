"""What every command shares: exit codes, argument types, output folders, logging to the terminal.

Exit codes: 0 success, 1 a certificate or a run failed, 2 bad input (the message names the
parameter and the condition), 130 interrupted (Ctrl-C; what was computed is kept).

**Output folders.**  A command writes into the folder the user gives (``--out``), by default a
folder under ``./out/`` (which the repository ignores), never into the committed ``results/``.
Each folder holds a manifest, ``thrust_nmpc-manifest.json``, recording which run wrote each file
(command line, time, status: complete / failed / interrupted); at the end of a run the command
lists the files of the folder that this run did not write ("stale": from earlier runs), so a table
is never read beside another run's CSVs without notice.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import math
import sys
import uuid
from pathlib import Path

from ..simulation import interrupts
from ..errors import ParameterError, RunInterrupted, ThrustNMPCError

MANIFEST = "thrust_nmpc-manifest.json"
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


# ---------------------------------------------------------------- argument types (argparse: exit 2)
def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be >= 1")
    return v


def int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{v} must be >= {low}")
        return v
    return parse


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} must be finite")
    return v


def positive_float(text: str) -> float:
    v = finite_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{v:g} must be > 0")
    return v


def nonnegative_float(text: str) -> float:
    v = finite_float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v:g} must be >= 0")
    return v


def float_at_least(low: float):
    def parse(text: str) -> float:
        v = finite_float(text)
        if v < low:
            raise argparse.ArgumentTypeError(f"{v:g} must be >= {low:g}")
        return v
    return parse


def solver_options(pairs: list[str]) -> dict:
    """``KEY=VALUE`` pairs (``--solver-option``) -> dict; values become int or float when they read
    as such.  Whether a name is an option of the solver is checked when the solver is built."""
    out = {}
    for p in pairs:
        if "=" not in p:
            raise ParameterError(f"--solver-option {p!r} must be KEY=VALUE")
        k, v = (s.strip() for s in p.split("=", 1))
        if not k:
            raise ParameterError(f"--solver-option {p!r}: the option name is empty")
        for cast in (int, float):
            try:
                v = cast(v)
                break
            except ValueError:
                continue
        out[k] = v
    return out


# ---------------------------------------------------------------- output folders and files
class OutputDir:
    """An output folder for one run, with its manifest (module doc)."""

    def __init__(self, path: str | Path, command: str, expect: list[str] = ()):
        """``expect``: names of the files the run will write; one that exists as a directory is an
        error now, before any computation (not after it)."""
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise ParameterError(f"--out {self.path}: exists and is not a directory")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ParameterError(f"--out {self.path}: cannot create the directory ({exc.strerror})") from None
        probe = self.path / f".thrust_nmpc-write-test-{uuid.uuid4().hex}"
        try:
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise ParameterError(f"--out {self.path}: the directory is not writable ({exc.strerror})") from None
        for name in expect:
            if (self.path / name).is_dir():
                raise ParameterError(f"--out {self.path}: {name} exists and is a directory (this run writes a file "
                                     "of that name); remove it or choose another --out")
        self.command = command
        self.run_id = uuid.uuid4().hex[:12]
        self.written: list[str] = []

    def file(self, name: str) -> Path:
        """Path of an output file of this run (recorded in the manifest)."""
        p = self.path / name
        if p.is_dir():
            raise ParameterError(f"--out {self.path}: {name} exists and is a directory")
        if name not in self.written:
            self.written.append(name)
        return p

    def finish(self, status: str) -> list[str]:
        """Write the manifest; return the stale files (in the folder, not written by this run)."""
        mpath = self.path / MANIFEST
        try:
            data = json.loads(mpath.read_text()) if mpath.exists() else {}
        except (OSError, ValueError):
            data = {}
        files = data.get("files", {}) if isinstance(data.get("files"), dict) else {}
        runs = data.get("runs", []) if isinstance(data.get("runs"), list) else []
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        runs.append({"run": self.run_id, "command": self.command, "argv": sys.argv[1:], "time": now,
                     "status": status, "files": self.written})
        for name in self.written:
            files[name] = {"run": self.run_id, "command": self.command, "time": now, "status": status}
        present = sorted(p.name for p in self.path.iterdir() if p.is_file() and p.name != MANIFEST
                         and not p.name.startswith(".thrust_nmpc-write-test"))
        stale = [n for n in present if n not in self.written]
        data = {"files": {n: files[n] for n in present if n in files}, "runs": runs[-50:],
                "stale_after_last_run": stale}
        mpath.write_text(json.dumps(data, indent=1))
        return stale


def output_file(path: str | Path, option: str = "--out") -> Path:
    """A single output file the user named: its folder is created; an existing directory or a
    place that cannot be written (tried: the file is opened for appending, and removed again when it
    did not exist) is an error naming ``option``."""
    p = Path(path)
    if p.is_dir():
        raise ParameterError(f"{option} {p}: is a directory; give a file name")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"{option} {p}: cannot create {p.parent} ({exc.strerror})") from None
    existed = p.exists()
    try:
        with p.open("a"):
            pass
        if not existed:
            p.unlink()
    except OSError as exc:
        raise ParameterError(f"{option} {p}: cannot be written ({exc.strerror})") from None
    return p


def report_stale(out: OutputDir, status: str) -> None:
    stale = out.finish(status)
    if stale:
        shown = ", ".join(stale[:8]) + (f" and {len(stale) - 8} more" if len(stale) > 8 else "")
        print(f"note: {out.path} also holds {len(stale)} file(s) this run did not write (stale, from earlier "
              f"runs; see {MANIFEST}): {shown}", file=sys.stderr)


# ---------------------------------------------------------------- running a command
class _StderrHandler(logging.StreamHandler):
    """A handler writing to the ``sys.stderr`` of the moment (a redirected stderr is honoured, and a
    stream closed since the handler was added is never written to)."""

    def __init__(self):
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def setup_logging(verbose: bool) -> None:
    """Library log records to the terminal: warnings always, progress (INFO) when ``verbose``."""
    root = logging.getLogger("thrust_nmpc")
    if not any(getattr(h, "_thrust_nmpc_cli", False) for h in root.handlers):
        h = _StderrHandler()
        h.setFormatter(logging.Formatter("%(message)s"))
        h._thrust_nmpc_cli = True  # type: ignore[attr-defined]
        root.addHandler(h)
    root.setLevel(logging.INFO if verbose else logging.WARNING)


def guarded(run, args, argv, prog: str) -> int:
    """Run a command: honour THRUST_NMPC_IPOPT (only for a real command line, ``argv is None``);
    the package's errors become a message and exit code 2; Ctrl-C (recorded by
    :func:`thrust_nmpc.simulation.interrupts.watching`, so that it is not lost) exits 130; a file that cannot be
    written after the checks at the start (a full disk: OSError) is a message and exit code 1."""
    try:
        if argv is None:
            from ..nmpc.ipopt_library import ensure_ipopt_library
            ensure_ipopt_library()
        with interrupts.watching():         # a Ctrl-C is never lost (thrust_nmpc.simulation.interrupts)
            return int(run(args) or 0)
    except ThrustNMPCError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (RunInterrupted, KeyboardInterrupt) as exc:
        print(f"{prog}: interrupted{': ' + str(exc) if str(exc) else ''}; what was computed is kept",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:                 # e.g. the disk filled up while writing an output
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
