"""The README's "Use it from Python" example runs as written (small budgets, a few seconds)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import trimesh

README = Path(__file__).resolve().parents[1] / "README.md"


def python_block(section: str) -> str:
    """The first ```python block after the heading ``## {section}``."""
    text = README.read_text(encoding="utf-8")
    start = text.index(f"## {section}\n")
    m = re.compile(r"```python\n(.*?)```", re.S).search(text, start)
    assert m is not None, f"no python block under '## {section}'"
    nxt = text.find("\n## ", start + 1)
    assert nxt == -1 or m.start() < nxt, f"the python block is not inside '## {section}'"
    return m.group(1)


def _tiny_dataset(root: Path) -> None:
    """Stand-in for the folder `qdgset generate --out qdgset-out` writes: one object, three grasps."""
    from qdgset.dataset import Dataset, GraspSet, ObjectInfo

    mesh = root.parent / "box.obj"
    trimesh.creation.box(extents=[0.05, 0.07, 0.12]).export(mesh)
    n = 3
    labels = dict(valid=np.ones(n), touched=np.ones(n), success=np.ones(n), fitness=np.full(n, 2),
                  robust=np.array([1, 0, 1]), quality=np.array([1.0, 2 / 3, 1.0]))
    labels["fitness"][1] = 1
    run = dict(method="test", protocol="qdg-shake@1", seed=0, evaluations_total=10, evaluations_valid_first=3, elapsed_s=0.1)
    with Dataset.create(root) as ds:
        ds.add_mesh("box", mesh, source="test", mass=0.2)
        ds.write_grasps("box", GraspSet(transforms=np.tile(np.eye(4), (n, 1, 1)), labels=labels,
                                        obj=ObjectInfo(file="box.obj"), run=run))


def test_use_it_from_python(tmp_path, monkeypatch, capsys):
    code = python_block("Use it from Python")
    assert "load_dataset_arrays" in code and "build_search" in code and "evaluate(" in code
    assert len(code.strip().splitlines()) <= 20
    _tiny_dataset(tmp_path / "qdgset-out")
    monkeypatch.chdir(tmp_path)
    scope: dict = {"__name__": "__readme__"}
    exec(compile(code, str(README), "exec"), scope)
    out = capsys.readouterr().out
    assert "(3, 4, 4)" in out
    assert scope["poses"].ndim == 3 and scope["poses"].shape[1:] == (4, 4)
    assert len(scope["res"]) == 200
    assert scope["p"].shape == (len(scope["poses"]),) and ((scope["p"] >= 0) & (scope["p"] <= 1)).all()


# ------------------------------------------------------------------ the README's named defaults

#: The README names the defaults on one line that starts with this marker (an HTML comment above it
#: says that this test reads it).
DEFAULTS_MARKER = "Defaults: "
_DEFAULT_KINDS = ("search method", "protocol", "transfer")


def readme_defaults(text: str | None = None) -> dict[str, str]:
    """The names on the README's ``Defaults:`` line: ``{"search method": ..., "protocol": ..., "transfer": ...}``."""
    text = README.read_text(encoding="utf-8") if text is None else text
    lines = [ln for ln in text.splitlines() if ln.startswith(DEFAULTS_MARKER)]
    assert len(lines) == 1, f"README.md must hold exactly one line starting {DEFAULTS_MARKER!r}, found {len(lines)}"
    found = dict(re.findall(r"(search method|protocol|transfer) `([^`]+)`", lines[0]))
    assert set(found) == set(_DEFAULT_KINDS), f"the Defaults line must name {_DEFAULT_KINDS}, got {sorted(found)}"
    return found


def code_defaults() -> dict[str, str]:
    """What the code uses when nothing is named, and what the default job runs."""
    from qdgset.pipeline.bootstrap import DEFAULT_VARIANT
    from qdgset.pipeline.config import default_config
    from qdgset.search import DEFAULT_METHOD
    from qdgset.sim.protocol import DEFAULT_PROTOCOL

    job = default_config()
    assert (job.method, job.protocol, job.transfer_variant) == (DEFAULT_METHOD, DEFAULT_PROTOCOL, DEFAULT_VARIANT)
    return {"search method": DEFAULT_METHOD, "protocol": DEFAULT_PROTOCOL, "transfer": DEFAULT_VARIANT}


def _kind_of(token: str) -> str | None:
    """Which kind of default a backticked README token names, if any."""
    from qdgset.errors import ConfigError
    from qdgset.pipeline.bootstrap import BASES, parse_variant
    from qdgset.search import METHODS
    from qdgset.sim.protocol import PROTOCOLS

    if token in METHODS:
        return "search method"
    if token in PROTOCOLS:
        return "protocol"
    if token.split("+")[0] in BASES:
        try:
            parse_variant(token)
        except ConfigError:
            return None
        return "transfer"
    return None


def test_readme_names_the_code_defaults():
    """The Defaults line names what the code uses; it fails when either side changes alone."""
    readme, code = readme_defaults(), code_defaults()
    assert readme == code, f"README.md's Defaults line names {readme}; the code's defaults are {code}"


def test_readme_calls_nothing_else_the_default():
    """No sentence of the README that says "default" names another method, protocol or transfer."""
    text = README.read_text(encoding="utf-8")
    defaults = code_defaults()
    bad = []
    for sentence in re.split(r"(?<=[.;:!?])\s+|\n\s*\n|\n(?=[-#|`<])", text):
        if not re.search(r"\bdefaults?\b", sentence, re.I):
            continue
        for token in re.findall(r"`([^`\n]+)`", sentence):
            kind = _kind_of(token)
            if kind is not None and token != defaults[kind]:
                bad.append(f"{kind} {token!r} (the default is {defaults[kind]!r}) in: {' '.join(sentence.split())[:160]}")
    assert not bad, "README.md calls something the default that is not:\n" + "\n".join(bad)


def test_defaults_check_catches_a_change():
    """The check above is not vacuous: a README naming an old default is caught."""
    text = README.read_text(encoding="utf-8")
    line = next(ln for ln in text.splitlines() if ln.startswith(DEFAULTS_MARKER))
    stale = text.replace(line, line.replace(f"`{code_defaults()['search method']}`", "`contact-curious`"))
    assert readme_defaults(stale) != code_defaults()
    assert _kind_of("contact-curious") == "search method" and _kind_of("qdg-shake@1") == "protocol"
    assert _kind_of("robust+screen") == "transfer" and _kind_of("panda") is None


def test_readme_job_file_parses(tmp_path):
    """The README's ``my_job.toml`` holds only keys that ``qdgset generate`` knows."""
    import tomllib

    from qdgset.pipeline.config import parse_config

    text = README.read_text(encoding="utf-8")
    m = re.search(r"```toml\n(.*?)```", text, re.S)
    assert m is not None, "no toml block in README.md"
    data = tomllib.loads(m.group(1))
    assert str(data.get("gripper", "")).endswith(".yaml")
    data["gripper"] = "panda"  # the user's spec file is theirs; the key is what is checked here
    for s in data["sources"]:
        (tmp_path / s["root"]).mkdir()
    cfg = parse_config(data, base_dir=tmp_path, name="my_job.toml")
    assert cfg.sources[0].kind == "folder" and cfg.budget == data["budget"]


def test_readme_lists_every_docs_page():
    """"Where the rest is documented" links every page of docs/."""
    text = README.read_text(encoding="utf-8")
    start = text.index("## Where the rest is documented\n")
    end = text.find("\n## ", start + 1)
    section = text[start:end if end != -1 else None]
    pages = sorted(p.name for p in (README.parent / "docs").glob("*.md"))
    missing = [p for p in pages if f"](docs/{p})" not in section]
    assert not missing, f"README.md's 'Where the rest is documented' lacks {missing}"
