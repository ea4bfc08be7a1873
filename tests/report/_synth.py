"""A small synthetic dataset for the report tests: real meshes, well-formed grasp files, fake labels.

Sources ``ycb`` (3 core objects, each with 3 augmentations) and ``shapenet`` (2 core objects
rescaled by a recorded factor), one failed and one pending object, and per-generation histories for
some objects (a run log file, and one as a ``run/history`` JSON attribute). No physics: poses are
placed on the surface with the approach along the inward normal, labels drawn at random but
consistent (robust ⇒ success ⇒ touched ⇒ valid).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from qdgset.dataset.folder import Dataset
from qdgset.dataset.graspfile import GraspSet, ObjectInfo
from qdgset.grippers import panda


def surface_grasps(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    pts, fi = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(1 << 31)))
    normals = mesh.face_normals[fi]
    T = np.empty((n, 4, 4))
    for k in range(n):
        approach = -normals[k] + rng.normal(scale=0.15, size=3)
        closing = np.cross(approach, rng.normal(size=3))
        T[k] = panda.grasp_pose(pts[k] - 0.01 * normals[k], approach, closing)
    return T


def synth_grasps(mesh: trimesh.Trimesh, n: int, *, seed: int, p_success: float = 0.6, history: bool = False,
                 hold: str | None = None, **run) -> GraspSet:
    """Fake labels on surface poses. ``hold``: None, no hold estimates (a file written before
    qdg-shake@4); "levels", the posterior mean (h + 1) / 12 of the 10 re-trials under a uniform
    prior; "continuous", distinct values (more than the summary keeps as levels). NaN where the
    quality is NaN (no re-trial ran)."""
    rng = np.random.default_rng(seed)
    t = surface_grasps(mesh, n, rng)
    valid = rng.random(n) < 0.9
    touched = valid & (rng.random(n) < 0.9)
    success = touched & (rng.random(n) < p_success)
    fitness = np.where(success, rng.integers(0, 3, n), 0)
    robust = success & (fitness == 2)
    holds = rng.binomial(10, rng.beta(3, 2, n))
    quality = np.where(success, holds / 10.0, np.nan)
    quality[np.flatnonzero(success)[:3]] = np.nan  # a few successes without measured quality
    labels = dict(valid=valid, touched=touched, success=success, fitness=fitness, robust=robust, quality=quality)
    if hold is not None:
        est = (holds + 1) / 12.0 if hold == "levels" else np.random.default_rng(seed + 1000).uniform(0.05, 0.95, n)
        labels["hold_estimate"] = np.where(np.isfinite(quality), est, np.nan)
        labels["hold_lower"] = np.where(np.isfinite(quality), 0.5 * est, np.nan)
    r = dict(method="contact-me-scs", protocol="qdg-shake@1", seed=seed, code_version="test",
             evaluations_total=int(20 * n), evaluations_valid_first=int(4 * n), elapsed_s=3.0)
    if history:
        ev = np.linspace(500, 20 * n, 12)
        r["history"] = json.dumps([{"generation": g, "evaluations": float(e), "robust": int(robust.sum() * (g + 1) / 12)}
                                   for g, e in enumerate(ev)])
    r.update(run)
    return GraspSet(transforms=t, labels=labels,
                    obj=ObjectInfo(file="x", scale=1.0, mass=0.2, com=mesh.center_mass, density=500.0, friction=1.0),
                    run=r)


def make_synthetic_dataset(root: Path, *, grasps_per_object: int = 300, n_aug: int = 3) -> Path:
    root = Path(root)
    src = root.parent / f"_meshes_{root.name}"
    src.mkdir(parents=True, exist_ok=True)
    cores = {
        "ycb_box": ("ycb", trimesh.creation.box(extents=(0.06, 0.09, 0.16))),
        "ycb_can": ("ycb", trimesh.creation.cylinder(radius=0.035, height=0.11, sections=48)),
        "ycb_ball": ("ycb", trimesh.creation.icosphere(subdivisions=3, radius=0.04)),
        "sn_mug": ("shapenet", trimesh.creation.annulus(r_min=0.03, r_max=0.04, height=0.09, sections=48)),
        "sn_cone": ("shapenet", trimesh.creation.cone(radius=0.04, height=0.1, sections=48)),
    }
    logs = root / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    with Dataset.create(root) as ds:
        seed = 0
        for name, (source, mesh) in cores.items():
            path = src / f"{name}.obj"
            mesh.export(path)
            extra = {"rescale_factor": 0.5 if name == "sn_mug" else 0.8} if source == "shapenet" else None
            ds.add_mesh(name, path, source=source, mass=0.2, extra=extra)
            seed += 1
            g = synth_grasps(mesh, grasps_per_object, seed=seed, history=(name == "ycb_box"))
            ds.write_grasps(name, g)
            if name in ("ycb_can", "ycb_ball"):
                ev = np.linspace(500, 20 * grasps_per_object, 10)
                with open(logs / f"{name}.jsonl", "w") as f:
                    f.write(json.dumps({"event": "start", "object": name}) + "\n")
                    for k, e in enumerate(ev):
                        f.write(json.dumps({"generation": k, "evaluations": float(e),
                                            "robust": int(g.robust.sum() * np.sqrt((k + 1) / len(ev))),
                                            "successes": int(g.success.sum() * (k + 1) / len(ev))}) + "\n")
            if source != "ycb":
                continue
            rng = np.random.default_rng(seed)
            for a in range(n_aug):
                D = np.diag(rng.uniform(0.5, 1.5, 3))
                m = mesh.copy()
                c = m.bounds.mean(0)
                m.vertices = c + (m.vertices - c) @ D.T
                aname = f"{name}_aug{a:03d}"
                apath = src / f"{aname}.obj"
                m.export(apath)
                ds.add_mesh(aname, apath, source=source, mass=0.2, core_object=name, augmentation=D,
                            augmentation_index=a)
                seed += 1
                # the bootstrap step re-evaluates the core's successes: fewer carry over on stronger deformations
                p = 0.75 if a < 2 else 0.25
                ga = synth_grasps(m, int(g.success.sum()), seed=seed, p_success=p, bootstrap_from=name,
                                  core_object=name, source=source, evaluations_total=int(g.success.sum()) * 4)
                ds.write_grasps(aname, ga)
        # a failed and a pending object
        for name, status in (("ycb_broken", "failed"), ("ycb_todo", "pending")):
            path = src / f"{name}.obj"
            trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(path)
            ds.add_mesh(name, path, source="ycb", mass=0.1)
            if status == "failed":
                ds.catalog.mark_failed(name, "MeshError: synthetic failure for the report test")
    return root


def synth_hand_grasps(mesh: trimesh.Trimesh, n: int, *, seed: int, hand=None, record: dict | None = None) -> GraspSet:
    """Fake labels on surface poses of a multi-finger hand's file (docs/file-format.md, "Hands"):
    each grasp's joints at rest part of the way along a random synergy (``grasp_qpos``; NaN in every
    fifth row, where the readers fall back to ``pregrasp_qpos``). ``hand``: a HandSpec (its record
    in ``run/gripper_json``); None: a hand that is nowhere to be found, with the JSON ``record``."""
    rng = np.random.default_rng(seed)
    g = synth_grasps(mesh, n, seed=seed, protocol="qdg-hand@2")
    if hand is not None:
        joints, syn = hand.joints, tuple(s.name for s in hand.synergies)
        k = rng.integers(0, len(syn), n)
        pre = np.tile(hand.preshape, (n, 1))
        rest = np.stack([hand.targets(int(s), float(t)) for s, t in zip(k, rng.uniform(0.3, 1.0, n))])
        squeeze = np.stack([hand.targets(int(s)) for s in k])
        gj, name, span = hand.to_json(), hand.name, hand.span
    else:
        rec = {"name": "ghost_hand", "path": "/nonexistent/ghost_hand.yaml", "span_m": 0.12, "reach_m": 0.15,
               **(record or {})}
        joints, syn = ("j0", "j1"), ("pinch",)
        k = np.zeros(n, int)
        pre = np.zeros((n, 2))
        rest = squeeze = np.full((n, 2), 0.5)
        gj, name, span = json.dumps(rec), rec["name"], rec["span_m"]
    rest = rest.copy()
    rest[::5] = np.nan  # never simulated (say): drawn at the pre-grasp
    g.hand = {"joint_names": joints, "synergy_names": syn, "synergy": k, "pregrasp_qpos": pre,
              "grasp_qpos": rest, "squeeze_qpos": squeeze}
    g.run.update(gripper=name, gripper_json=gj)
    g.gripper_type = name
    g.gripper_configuration = round(float(span), 9)
    return GraspSet(transforms=g.transforms, labels=g.labels, obj=g.obj, run=g.run, gripper_type=g.gripper_type,
                    gripper_configuration=g.gripper_configuration, hand=g.hand)


def make_hand_dataset(root: Path, hands: dict, *, grasps_per_object: int = 60) -> Path:
    """A dataset of one object per entry ``{name: HandSpec or None (a hand not found)}`` on a mug-sized
    cylinder, as :func:`make_synthetic_dataset` writes its objects."""
    root = Path(root)
    mesh = trimesh.creation.cylinder(radius=0.035, height=0.1, sections=32)
    with Dataset.create(root) as ds:
        for seed, (name, hand) in enumerate(hands.items()):
            ds.add_mesh(name, mesh, source="ycb", mass=0.1)
            ds.write_grasps(name, synth_hand_grasps(mesh, grasps_per_object, seed=seed + 1, hand=hand))
    return root
