"""Shared helpers for the dataset-layer tests: small synthetic grasp sets and meshes (no physics)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from qdgset.dataset.graspfile import GraspSet, ObjectInfo


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


def make_grasps(n: int = 20, *, seed: int = 0, mesh_file: str = "../meshes/box.obj", genomes: bool = True,
                protocol: str = "qdg-shake@1", **run) -> GraspSet:
    rng = np.random.default_rng(seed)
    t = np.tile(np.eye(4), (n, 1, 1))
    t[:, :3, :3] = random_rotations(rng, n)
    t[:, :3, 3] = rng.uniform(-0.1, 0.1, size=(n, 3))
    valid = rng.random(n) < 0.8
    touched = valid & (rng.random(n) < 0.8)
    success = touched & (rng.random(n) < 0.7)
    fitness = np.where(success, rng.integers(0, 3, n), 0)
    robust = success & (fitness == 2)
    quality = np.where(success, rng.integers(0, 11, n) / 10.0, np.nan)
    labels = dict(valid=valid, touched=touched, success=success, fitness=fitness, robust=robust, quality=quality,
                  dr_holds=np.where(success, np.round(np.nan_to_num(quality) * 10), 0), dr_trials=np.where(success, 10, 0))
    r = dict(method="contact-me-scs", protocol=protocol, seed=seed, code_version="test", evaluations_total=10 * n,
             evaluations_valid_first=n, elapsed_s=1.5)
    r.update(run)
    return GraspSet(
        transforms=t,
        labels=labels,
        obj=ObjectInfo(file=mesh_file, scale=1.0, mass=0.2, com=[0.0, 0.0, 0.01], density=400.0, friction=1.0),
        run=r,
        genomes=rng.uniform(-1, 1, (n, 7)) if genomes else None,
    )


def write_box(path: Path, extents=(0.05, 0.06, 0.08)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=extents).export(path)
    return path



def make_dataset(root: Path, names=("box_a", "box_b"), *, source="procedural", seed=0, protocol="qdg-shake@1",
                 sizes=None, done=True, code_version="test"):
    """A small dataset folder with box meshes and synthetic grasp files (no physics)."""
    from qdgset.dataset.folder import Dataset

    root = Path(root)
    with Dataset.create(root) as ds:
        for i, name in enumerate(names):
            ext = (sizes[i] if sizes else (0.05 + 0.01 * i, 0.06, 0.08))
            mesh = write_box(root.parent / f"_src_{root.name}" / f"{name}.obj", ext)
            core = None
            if "_aug" in name:
                core = name.split("_aug")[0]
            ds.add_mesh(name, mesh, source=source, mass=0.2, core_object=core,
                        augmentation=np.diag([1.1, 0.9, 1.0]) if core else None,
                        augmentation_index=0 if core else None)
            if done:
                ds.write_grasps(name, make_grasps(20 + i, seed=seed + i, protocol=protocol, code_version=code_version))
    return root
