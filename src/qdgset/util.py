"""Small helpers every layer may use (this module imports nothing from qdgset).

- :func:`lazy_exports`: a package ``__init__`` re-exports its public names without importing its
  modules up front (importing ``qdgset.objects.augment`` should not load CoACD, nor ``qdgset.dataset``
  h5py, before they are needed).
- :func:`jsonable`: a value made of dicts, lists, numpy arrays and scalars turned into what
  :func:`json.dumps` writes as standard JSON (NaN and infinities become null).
- :func:`cache_root`: ``$QDGSET_CACHE``, or ``~/.cache/qdgset`` (decompositions, built-in meshes).
"""

from __future__ import annotations

import importlib
import math
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Module ``__getattr__`` and ``__dir__`` for ``package``: each name of ``exports`` (name →
    submodule) is imported from ``package.submodule`` on first access, then cached in the package.

    Use in an ``__init__.py``::

        __getattr__, __dir__ = lazy_exports(__name__, {"prepare_object": "prepare", ...})
    """
    exports = dict(exports)

    def __getattr__(name: str) -> Any:
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__


def jsonable(v: Any) -> Any:
    """``v`` with numpy arrays and scalars as Python lists and numbers, dict keys as strings, bytes
    as text and non-finite floats as None, recursively (numpy is not imported here)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if type(v).__module__ == "numpy" and hasattr(v, "tolist"):  # ndarray or numpy scalar
        return jsonable(v.tolist())
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    return v


def cache_root() -> Path:
    """The folder of qdgset's caches: ``$QDGSET_CACHE``, or ``~/.cache/qdgset`` where it is unset."""
    return Path(os.environ.get("QDGSET_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "qdgset"))
