"""``qdgset bench SECTION``: benchmark commands that print measured figures.

Sections are the modules ``qdgset.bench.<section>``; each defines ``register(subparsers)`` adding
its own sub-command. Targets live in these commands, never in timed unit tests.

``qdgset`` imports every CLI module to build its parser, and this one imports every bench module
to register its section: the bench modules therefore make their heavy imports (the simulator,
meshes, files) inside the functions that need them (see each module's docstring).
"""

from __future__ import annotations

import importlib
import pkgutil

import qdgset.bench as bench_pkg


def register(sub) -> None:
    parser = sub.add_parser("bench", help="run a benchmark section and print its figures")
    bench_sub = parser.add_subparsers(dest="section", metavar="SECTION")
    bench_sub.required = True
    for info in sorted(pkgutil.iter_modules(bench_pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"qdgset.bench.{info.name}")
        if hasattr(module, "register"):
            module.register(bench_sub)
