"""Regenerate docs/cli.md from the command line's own parser: ``python docs/make_cli.py``.

Every subcommand (and every ``qdgset bench`` section) gets its one-line summary, its description
and its full ``--help`` text, so the page says exactly what the installed ``qdgset`` accepts.
tests/test_docs.py fails when a subcommand is missing from the page: rerun this script then.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
WIDTH = "100"

INTRO = """# Command line reference

Generated from the parser by `python docs/make_cli.py`; do not edit by hand. `qdgset COMMAND --help`
prints the same text. Conventions for every command: lengths in metres, masses in kilograms, poses
as `T_object_gripper` (see [conventions.md](conventions.md)); expected failures (a missing file, a
bad option value) print one line `qdgset COMMAND: error: ...` and exit with status 2.

"""


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return None


def _summaries(sub: argparse._SubParsersAction) -> dict[str, str]:
    return {a.dest: (a.help or "") for a in sub._choices_actions}


def commands() -> list[tuple[str, str, argparse.ArgumentParser]]:
    """``(full name, summary, parser)`` of every subcommand, bench sections as ``bench NAME``."""
    os.environ["COLUMNS"] = WIDTH
    from qdgset.cli import build_parser

    root = build_parser()
    sub = _subparsers(root)
    assert sub is not None
    out = []
    helps = _summaries(sub)
    for name in sorted(sub.choices):
        p = sub.choices[name]
        out.append((name, helps.get(name, ""), p))
        inner = _subparsers(p)
        if inner is not None:
            ih = _summaries(inner)
            for sec in sorted(inner.choices):
                out.append((f"{name} {sec}", ih.get(sec, ""), inner.choices[sec]))
    return out


def render() -> str:
    cmds = commands()
    lines = [INTRO, "| command | what it does |", "|---|---|"]
    for name, summary, _ in cmds:
        anchor = "qdgset-" + name.replace(" ", "-")
        lines.append(f"| [`qdgset {name}`](#{anchor}) | {summary.replace('|', '/')} |")
    lines.append("")
    for name, summary, p in cmds:
        lines.append(f"## qdgset {name}")
        lines.append("")
        if summary:
            lines.append(summary[0].upper() + summary[1:] + ".")
            lines.append("")
        lines.append("```text")
        lines.append(p.format_help().rstrip())
        lines.append("```")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else HERE / "cli.md"
    out.write_text(render(), encoding="utf-8")
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
