"""Command line entry point: ``qdgset SUBCOMMAND ...``.

Every module in this package that defines ``register(subparsers)`` adds its subcommands; the
``bench`` command likewise discovers ``qdgset.bench.*`` sections. Each subcommand's handler is a
function ``(args) -> int`` stored as ``args.func``. Expected failures (bad input, missing files) are
raised as :class:`qdgset.errors.QdgsetError` and printed as one clear line with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from qdgset import __version__
from qdgset.errors import QdgsetError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="qdgset", description="Quality-Diversity generation of labelled 6-DoF grasp datasets."
    )
    parser.add_argument("--version", action="version", version=f"qdgset {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except QdgsetError as exc:
        print(f"qdgset {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"qdgset {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
