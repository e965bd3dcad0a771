"""The reader behind :meth:`Controller.from_file <thrust_nmpc.nmpc.controller.Controller.from_file>`,
without the NMPC layer depending on the io layer.

The file formats (scenario files, design files, the packaged registry keys) belong to the io layer
(:func:`thrust_nmpc.io.scenario_files.load_controller_config`).  The NMPC layer sits below it, so it does
not import it: it asks the reader registered here.  The package root (``thrust_nmpc/__init__.py``,
above every layer and always imported before any of its modules) registers the io layer's reader;
an application may register another one (a database of designs, say) with :func:`set_reader`.
A reader takes a path (or a registry key) and returns ``(design, settings, state_constraints)``.
"""

from __future__ import annotations

from typing import Callable

from ..errors import ParameterError

__all__ = ["set_reader", "read"]

_READER: Callable | None = None


def set_reader(reader: Callable) -> Callable | None:
    """Make ``reader(path) -> (design, settings, state_constraints)`` the one ``Controller.from_file``
    uses; returns the previous one."""
    global _READER
    if not callable(reader):
        raise ParameterError(f"reader={reader!r} must be callable: path -> (design, settings, state_constraints)")
    previous, _READER = _READER, reader
    return previous


def read(path):
    """(design, settings, state constraints) of the file at ``path``, by the registered reader."""
    if _READER is None:                      # pragma: no cover - the package root registers one
        raise ParameterError("no controller-file reader is registered (thrust_nmpc.nmpc.controller_files.set_reader)")
    return _READER(path)
