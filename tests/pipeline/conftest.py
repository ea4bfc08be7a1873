"""Fixtures of the pipeline tests: a folder of small boxes, tiny job files, dataset comparison."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

VENV_BIN = Path(sys.executable).parent
#: Tiny settings: every test job must finish in seconds on a shared 2-vCPU machine.
TINY = {"budget": 200, "batch_size": 100, "dr_trials": 3}


def qdgset_exe() -> list[str]:
    exe = VENV_BIN / "qdgset"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "qdgset"]


@pytest.fixture
def boxes(tmp_path) -> Path:
    """Three small closed boxes (they fit the 8 cm opening) in a folder source."""
    d = tmp_path / "objects"
    d.mkdir()
    for name, ext in (("box_a", (0.04, 0.05, 0.06)), ("box_b", (0.03, 0.03, 0.08)), ("box_c", (0.05, 0.035, 0.05))):
        trimesh.creation.box(extents=ext).export(d / f"{name}.obj")
    return d


def write_toml(path: Path, root: Path, *, seed: int = 3, k: int = 1, extra: str = "", **settings) -> Path:
    s = dict(TINY)
    s.update(settings)
    lines = [f"seed = {seed}"] + [f"{key} = {val!r}" for key, val in s.items()]
    lines += [extra, "[augmentation]", f"count = {k}", "", "[[sources]]", 'kind = "folder"', f'root = "{root.as_posix()}"', ""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def env() -> dict:
    e = dict(os.environ)
    e.setdefault("PYTHONUNBUFFERED", "1")
    return e


# Catalog columns that must agree between two runs of the same config and seed (times, workers,
# attempts and code versions may differ).
SAME_COLUMNS = (
    "name", "source", "mesh_file", "mesh_sha256", "scale", "mass", "size", "core_object", "augmentation_index",
    "augmentation_json", "status", "grasps", "successes", "robust", "budget", "evaluations",
    "evaluations_valid_first", "grasp_file", "method", "protocol", "seed", "bootstrap_from",
)
VARYING_RUN_ATTRS = ("elapsed_s", "code_version")


def catalog_rows(root: Path) -> dict[str, dict]:
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(root) as cat:
        return {r.name: {c: getattr(r, c) for c in SAME_COLUMNS} for r in cat.objects()}


def grasp_contents(path: Path) -> dict:
    from qdgset.dataset.graspfile import read_grasp_file

    g = read_grasp_file(path)
    out = {"transforms": g.transforms, "descriptors": g.descriptors, "genomes": g.genomes, "obj_file": g.obj.file,
           "mass": g.obj.mass, "com": g.obj.com}
    out.update({f"label/{k}": v for k, v in g.labels.items()})
    out.update({f"run/{k}": v for k, v in g.run.items() if k not in VARYING_RUN_ATTRS})
    return out


def assert_same_dataset(a: Path, b: Path) -> None:
    ra, rb = catalog_rows(a), catalog_rows(b)
    assert sorted(ra) == sorted(rb)
    for name in ra:
        assert ra[name] == rb[name], name
        if ra[name]["status"] != "done":
            continue
        ca, cb = grasp_contents(a / ra[name]["grasp_file"]), grasp_contents(b / rb[name]["grasp_file"])
        assert sorted(ca) == sorted(cb), name
        for key in ca:
            va, vb = ca[key], cb[key]
            if isinstance(va, np.ndarray) or isinstance(vb, np.ndarray):
                np.testing.assert_array_equal(va, vb, err_msg=f"{name}: {key}")
            else:
                assert va == vb, f"{name}: {key}"


def assert_consistent(root: Path) -> None:
    """Every done object: one row, its grasp file there, readable, matching its checksum; no other grasp files."""
    from qdgset.dataset.catalog import open_catalog
    from qdgset.dataset.graspfile import file_sha256, read_grasp_file

    with open_catalog(root) as cat:
        done = cat.objects(status="done")
        names = [r.name for r in cat.objects()]
        assert len(names) == len(set(names))
        for r in done:
            p = root / r.grasp_file
            assert p.is_file(), r.name
            assert file_sha256(p) == r.grasp_sha256, r.name
            g = read_grasp_file(p)
            assert g.mesh_path() == (root / r.mesh_file).resolve()
            assert len(g) == r.grasps
    files = sorted(p.stem for p in (root / "grasps").glob("*.h5"))
    assert files == sorted(r.name for r in done)
