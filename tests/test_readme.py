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
