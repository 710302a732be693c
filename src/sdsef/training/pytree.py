"""Split a pytree into the leaves an optimiser trains and the rest, and join them again.

Like equinox's ``partition``/``combine``: the halves are pytrees of the same
structure holding None where the other half holds the leaf, so the optimiser's
state and gradients cover the trained leaves only.
"""

from __future__ import annotations

from typing import Any

import jax


def partition(tree: Any, mask: Any) -> tuple[Any, Any]:
    """``(trained, fixed)`` from a pytree and a like-shaped pytree of bools."""
    trained = jax.tree.map(lambda x, m: x if m else None, tree, mask)
    fixed = jax.tree.map(lambda x, m: None if m else x, tree, mask)
    return trained, fixed


def combine(trained: Any, fixed: Any) -> Any:
    """The inverse of :func:`partition`."""
    return jax.tree.map(lambda a, b: b if a is None else a, trained, fixed, is_leaf=lambda x: x is None)
