"""Helpers for tests of model files."""

from __future__ import annotations

from typing import Any


def written_before(est: Any, prefix: str) -> Any:
    """``est`` as loaded from a model file written before it stored the arrays ``prefix.*``:
    a new estimator of its class restored from its own state without them."""
    arrays = {k: v for k, v in est._state_arrays().items() if not k.startswith(f"{prefix}.")}
    old = type(est)(fps=est.fps_)
    old._restore(est._state_scalars(), arrays)
    return old
