"""The public Python API: each package's ``__init__`` re-exports its public names and maps its modules.

``qdgset.sim`` and ``qdgset.search`` join this list once their rewrite (issue 12) has landed; the
search package already follows the same pattern.
"""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import pytest

PACKAGES = ["qdgset.objects", "qdgset.grippers", "qdgset.sim", "qdgset.dataset", "qdgset.pipeline", "qdgset.report"]


@pytest.mark.parametrize("name", PACKAGES)
def test_every_exported_name_resolves(name):
    pkg = importlib.import_module(name)
    assert pkg.__all__, f"{name} exports nothing"
    for attr in pkg.__all__:
        value = getattr(pkg, attr)
        assert value is not None, f"{name}.{attr}"
        assert attr in dir(pkg)
    with pytest.raises(AttributeError):
        getattr(pkg, "no_such_name")


@pytest.mark.parametrize("name", PACKAGES)
def test_docstring_maps_every_module(name):
    pkg = importlib.import_module(name)
    doc = pkg.__doc__ or ""
    assert "Quick use::" in doc, f"{name}: the docstring should start with a short example"
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name.startswith("_"):
            continue
        assert f"{name}.{info.name}`" in doc, f"{name}: docstring does not mention module {info.name}"


def test_package_imports_stay_lazy():
    """Importing a package loads none of its modules (workers set their threads before numpy loads)."""
    code = (
        "import sys\n"
        f"for p in {PACKAGES!r}: __import__(p)\n"
        "print(sorted(m for m in sys.modules if m.startswith('qdgset.') and m.count('.') > 1))\n"
        "print('numpy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]", out[0]
    assert out[1] == "False"
