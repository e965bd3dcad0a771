"""Reading the project's TOML files, with ``base = "other.toml"`` inheritance.

A file (or any table in it) may say ``base = "other.toml"``: the other file is read first and this
table's keys override its keys (tables are merged one level deep).  ``base`` and ``vehicle`` paths
are relative to the file that names them; a bare name that is not found there (e.g.
``base = "table_iv_u_nmpc.toml"`` or ``vehicle = "crazyflie2"``) is looked up in the packaged data,
so that a user's own file can start from a packaged design.  A chain of ``base`` files that comes
back to a file already being read is an error naming the cycle.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import ParameterError
from .resources import packaged_file

#: keys whose string value is a file path, and the packaged folder where a bare name is looked up
PATH_KEYS = {"vehicle": "models"}


def _open(path: Path) -> dict:
    if path.is_dir():
        raise ParameterError(f"{path} is a directory, not a TOML file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"file {path} does not exist") from None
    except PermissionError:
        raise ParameterError(f"file {path} cannot be read (permission denied)") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path} is not valid TOML: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path} is not valid TOML: {exc}") from None


def resolve_path(name: str, folder: Path, kind: str, source: str, key: str) -> Path:
    """``name`` relative to ``folder``; else the packaged file of that bare name; else an error."""
    p = (folder / name).resolve()
    if p.is_file():
        return p
    packaged = packaged_file(kind, name)
    if packaged is not None:
        return packaged.resolve()
    raise ParameterError(f"{source}: {key}={name!r} names no file: neither {p} nor a packaged {kind} file")


def read_toml(path: str | Path, _stack: tuple[Path, ...] = ()) -> dict:
    """Read a TOML file and resolve its ``base`` chain and ``vehicle`` paths (module doc)."""
    path = Path(path).resolve()
    if path in _stack:
        chain = " -> ".join(str(p) for p in (*_stack, path))
        raise ParameterError(f"'base' files form a cycle: {chain}")
    data = _open(path)
    return _resolve(data, path.parent, str(path), (*_stack, path))


def _resolve(data: dict, folder: Path, source: str, stack: tuple[Path, ...]) -> dict:
    data = dict(data)
    for key, val in list(data.items()):
        if isinstance(val, dict):
            data[key] = _resolve(val, folder, f"{source}[{key}]", stack)
    for key, kind in PATH_KEYS.items():
        if isinstance(data.get(key), str):
            data[key] = str(resolve_path(data[key], folder, kind, source, key))
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ParameterError(f"{source}: base={base!r} must be a file name")
    merged = read_toml(resolve_path(base, folder, "scenarios", source, "base"), stack)
    for key, val in data.items():
        if isinstance(val, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **val}
        else:
            merged[key] = val
    return merged
