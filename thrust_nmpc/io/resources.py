"""The data shipped with the package (``thrust_nmpc/data``): vehicles (``models/``) and designs and
scenarios (``scenarios/``), found with :mod:`importlib.resources` so that they are there in an
installed wheel as in a source checkout (where ``models/`` and ``scenarios/`` at the top of the
repository are links to these folders)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import ParameterError

KINDS = ("models", "scenarios")


def data_dir(kind: str) -> Path:
    """Folder of the packaged ``kind`` ("models" or "scenarios") as a file-system path."""
    if kind not in KINDS:
        raise ParameterError(f"kind={kind!r} is not one of {KINDS}")
    path = Path(str(resources.files("thrust_nmpc") / "data" / kind))
    if not path.is_dir():   # pragma: no cover - only for a zip-imported package, which we do not support
        raise ParameterError(f"packaged data folder {path} is missing (thrust_nmpc must be installed unzipped)")
    return path


def packaged_file(kind: str, name: str) -> Path | None:
    """The packaged file ``name`` (with or without ``.toml``) of ``kind``, or None."""
    if "/" in name or "\\" in name:
        return None
    folder = data_dir(kind)
    for cand in (name, f"{name}.toml"):
        p = folder / cand
        if p.is_file():
            return p
    return None


def packaged_names(kind: str) -> list[str]:
    """Stems of the packaged TOML files of ``kind``, sorted."""
    return sorted(p.stem for p in data_dir(kind).glob("*.toml"))


def locate(key: str | Path, kind: str = "scenarios", what: str = "file") -> Path:
    """An existing file ``key``, or the packaged ``kind`` file of that bare name (``table_iv_u_nmpc``,
    ``scenario3``); a directory or a name that is neither is an error naming ``what``."""
    p = Path(key)
    if p.is_dir():
        raise ParameterError(f"{what} {str(key)!r} is a directory, not a TOML file")
    if p.is_file():
        return p
    packaged = packaged_file(kind, str(key))
    if packaged is not None:
        return packaged
    raise ParameterError(f"{what} {str(key)!r} does not exist (neither a file nor a packaged {kind} name; "
                         f"packaged: {', '.join(packaged_names(kind))})")
