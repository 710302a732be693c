"""A package's public names imported on first use: the face of a package without the cost of its modules.

``import sdsef`` (and so ``import sdsef.runtime``) must stay cheap and free of JAX, yet
``sdsef.fit`` must work: a module-level ``__getattr__`` (PEP 562) imports the module that
defines a name the first time the name is asked for.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, table: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``, resolving each name of ``table`` from the module it maps to."""

    def __getattr__(name: str) -> Any:
        if name in table:
            return getattr(import_module(table[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__
