"""Lazy re-exports for package facades (PEP 562): a name is imported from its module when first
used, so that importing a package (``import thrust_nmpc``, ``thrust_nmpc.nmpc``) loads nothing
heavy — no Pyomo until an NMPC solver is built; and :func:`import_reference`, the one reading of
the ``"module:attribute"`` references that registries keep instead of importing (the solver
registry, the design kinds' prediction models)."""

from __future__ import annotations

import importlib


def lazy_exports(package: str, names: dict[str, str]):
    """``(__getattr__, __dir__)`` for ``package`` whose public ``names`` map to ".module" paths."""

    def __getattr__(name: str):
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        globals_ = importlib.import_module(package).__dict__
        globals_[name] = value
        return value

    def __dir__():
        return sorted(set(names) | set(importlib.import_module(package).__dict__))

    return __getattr__, __dir__


def import_reference(ref):
    """The object a ``"module:attribute"`` (or ``"module:Class.attribute"``) string names, imported
    now; anything else is returned as it is."""
    if not isinstance(ref, str):
        return ref
    module, _, attr = ref.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj
