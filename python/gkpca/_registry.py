"""The estimator classes a model file may name, filled by the estimator modules.

``_io`` (the model file) looks a saved file's ``"estimator"`` up here and never imports the
estimator modules: each of them registers its classes when it is imported (``gkpca``'s
``__init__`` imports them all, and any ``gkpca.*`` import runs it first), so the file format
sits below the estimators in the import graph. Only classes registered here are saved or
loaded; nothing is ever imported by a name read from a file.

Examples
--------
>>> import gkpca
>>> from gkpca._registry import estimator_classes
>>> estimator_classes()["PCADenoiser"] is gkpca.PCADenoiser
True
"""

from __future__ import annotations

from typing import TypeVar

T = TypeVar("T", bound=type)

_CLASSES: dict[str, type] = {}


def register_estimator(cls: T) -> T:
    """Class decorator: ``cls`` may be saved to and loaded from a model file, by its name."""
    _CLASSES[cls.__name__] = cls
    return cls


def estimator_classes() -> dict[str, type]:
    """Class name -> class, for every registered estimator (a copy)."""
    return dict(_CLASSES)
