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
import sys
import uuid
from pathlib import Path

from ..checks import cli_type, integer, memory_request, number, seed
from ..checks import text as _text
from ..errors import ParameterError, RunInterrupted, ThrustNMPCError
from ..simulation import interrupts

MANIFEST = "thrust_nmpc-manifest.json"
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


# ---------------------------------------------------------------- argument types (argparse: exit 2)
# Every numeric argument goes through thrust_nmpc.checks (cli_type): one rule for what an integer,
# a finite number or a seed is, the same words in every message.
def positive_int(text: str) -> int:
    """An integer >= 1."""
    return cli_type(integer, low=1)(text)


def int_at_least(low: int):
    """An argparse type: an integer >= ``low``."""
    return cli_type(integer, low=low)


def finite_float(text: str) -> float:
    """A finite real number."""
    return cli_type(number)(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return cli_type(number, low=0.0, low_open=True)(text)


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    return cli_type(number, low=0.0)(text)


def float_at_least(low: float):
    """An argparse type: a finite number >= ``low``."""
    return cli_type(number, low=float(low))


def float_in(low: float, high: float):
    """An argparse type: a finite number in [low, high]."""
    return cli_type(number, low=float(low), high=float(high))


def seed_arg(text: str) -> int:
    """A random seed: an integer in [0, 2**63 - 1]."""
    return cli_type(seed)(text)


def size_arg(bytes_each: float, what: str, low: int = 1):
    """An argparse type: an integer >= ``low`` counting ``what``, each needing about
    ``bytes_each`` bytes; a count that would not fit in memory is refused (exit 2, naming the
    memory it would need) before anything is allocated."""
    as_int = cli_type(integer, low=low)

    def parse(text: str) -> int:
        n = as_int(text)
        try:
            return memory_request("value", n, bytes_each, what=what)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)[len("value: "):]) from None

    parse.__name__ = "integer"
    return parse


def text_arg(text: str) -> str:
    """A non-empty text (a file or folder name: '' is refused, never taken for the default)."""
    return cli_type(_text)(text)


def check_size(option: str, count: int, bytes_each: float, what: str) -> int:
    """``count`` items of ``bytes_each`` bytes each, refused (ParameterError naming ``option``)
    when they would not fit in memory: for sizes that are products of several arguments."""
    return memory_request(option, count, bytes_each, what=what)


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


# ---------------------------------------------------------------- controller settings of a command
#: --on-failure's words -> ControllerSettings.on_failure
POLICY_ALIASES = {"stop": "raise", "raise": "raise", "local": "local", "shift": "shift"}
MODES = ("rebuild", "persistent")


def add_settings_options(p: argparse.ArgumentParser, *, mode: bool = True, on_failure: bool = True,
                         solver_help: str | None = None) -> None:
    """The options that override controller settings (ControllerSettings): each defaults to None,
    "not given", so that what the file's ``[settings]`` say is what runs unless the user says
    otherwise (:func:`settings_overrides`)."""
    if mode:
        p.add_argument("--mode", choices=MODES, default=None,
                       help="persistent: one model per run, warm-started (real time; the default of "
                            "ControllerSettings); rebuild: a new Pyomo model every step (the paper's way, to "
                            "compare with its computing times). Default: the file's [settings]")
    p.add_argument("--solver", type=text_arg, default=None,
                   help=solver_help or "a registered backend (casadi_ipopt, casadi_fatrop, casadi_sqp, "
                                       "casadi_sqp_rti) or any pyomo SolverFactory name (default: the file's "
                                       "[settings], else cyipopt)")
    p.add_argument("--solver-option", action="append", default=None, metavar="KEY=VALUE",
                   help="solver option, repeatable (e.g. --solver-option tol=1e-10), over the file's")
    if on_failure:
        p.add_argument("--on-failure", choices=sorted(POLICY_ALIASES), default=None,
                       help="when a solve fails: stop the run (= raise), apply u_loc inside X_f (local), or the "
                            "next input of the last plan (shift); default: the file's [settings], else stop")


def settings_overrides(args) -> dict:
    """The controller settings the user gave on the command line (and only those)."""
    out = {}
    if getattr(args, "mode", None) is not None:
        out["mode"] = args.mode
    if getattr(args, "solver", None) is not None:
        out["solver"] = args.solver
    if getattr(args, "solver_option", None):
        out["solver_options"] = solver_options(args.solver_option)
    if getattr(args, "on_failure", None) is not None:
        out["on_failure"] = POLICY_ALIASES[args.on_failure]
    return out


#: the command-line option of each controller-settings field
OPTION_OF = {"mode": "--mode", "solver": "--solver", "solver_options": "--solver-option",
             "on_failure": "--on-failure"}


def apply_overrides(sc, given: dict, source: str):
    """(scenario with the user's settings over the file's, notes to print).  ``--solver-option``
    adds to the file's ``solver_options``; a ``--solver`` other than the file's starts from no
    options (the file's were written for its own solver: the note says they are dropped)."""
    notes = []
    if not given or sc.settings.law == "local":
        return sc, notes
    changes = dict(given)
    file_opts = sc.settings.solver_options
    if "solver" in given and given["solver"] != sc.settings.solver and file_opts:
        notes.append(f"note: {source}: its solver_options {file_opts} are for {sc.settings.solver!r}; "
                     f"not passed to --solver {given['solver']}")
        file_opts = {}
    if "solver_options" in given:
        changes["solver_options"] = {**file_opts, **given["solver_options"]}
    elif "solver" in given:
        changes["solver_options"] = file_opts
    return sc.with_settings(**changes), notes


def check_settings(sc, given: dict, source: str) -> None:
    """The controller settings of a run checked before the first run: the solver name for its
    mode (:func:`thrust_nmpc.nmpc.registry.check_solver`) and its options
    (:func:`thrust_nmpc.nmpc.backends.options.validated_options`); the message says where the
    bad value came from (the command line's option or the file's ``[settings]``).  u_loc alone
    solves nothing, but a solver named on the command line is still checked (never accepted
    unread)."""
    from ..errors import SolveError
    from ..nmpc.backends.options import validated_options
    from ..nmpc.registry import check_solver
    st = sc.settings
    if st.law == "local":
        if "solver" in given:
            try:
                check_solver(given["solver"], given.get("mode", "persistent"))
            except (ParameterError, SolveError) as exc:
                raise type(exc)(f"--solver: {exc}") from None
        return

    def where(*fields) -> str:
        opts = [OPTION_OF[f] for f in fields if f in given]
        return ", ".join(opts) if opts else f"{source} [settings]"

    try:
        check_solver(st.solver, st.mode)
    except (ParameterError, SolveError) as exc:
        raise type(exc)(f"{where('solver', 'mode')}: {exc}") from None
    try:
        validated_options(st.solver, st.solver_options)
    except ParameterError as exc:
        raise ParameterError(f"{where('solver_options', 'solver')}: {exc}") from None


# ---------------------------------------------------------------- JSON that is JSON
def jsonable(obj):
    """``obj`` with NaN and ±inf (not JSON) as None, numpy scalars and arrays as Python values."""
    import math as _math

    import numpy as np
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if _math.isfinite(v) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def json_text(obj, indent: int = 1) -> str:
    """Strict JSON of ``obj`` (:func:`jsonable`: a NaN is written null, never ``NaN``)."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)


# ---------------------------------------------------------------- output folders and files
class OutputDir:
    """An output folder for one run, with its manifest (module doc)."""

    def __init__(self, path: str | Path, command: str, expect: list[str] = ()):
        """``expect``: names of the files the run will write; one that exists as a directory is an
        error now, before any computation (not after it)."""
        if not isinstance(path, Path) and not str(path).strip():
            raise ParameterError(f"--out {str(path)!r} must name a folder")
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
    if not isinstance(path, Path) and not str(path).strip():
        raise ParameterError(f"{option} {str(path)!r} must name a file")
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
