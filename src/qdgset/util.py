"""Small helpers every layer may use (this module imports nothing from qdgset).

- :func:`lazy_exports`: a package ``__init__`` re-exports its public names without importing its
  modules up front (importing ``qdgset.objects.augment`` should not load CoACD, nor ``qdgset.dataset``
  h5py, before they are needed).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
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
