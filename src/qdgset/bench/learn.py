"""``qdgset bench learn``: the grasp model judged on objects it has never seen, and the learned
bootstrap of the search against the default search (docs/learning.md, "The learning benchmark").

1. **Split** by object id, fixed and printed: the ACRONYM folder's objects (``Category_id``; both
   scales of one id stay together) and the five YCB scans (when present), ranked per source by a
   salted SHA-256 of the id; the first quarter of each source (rounded up, never all) is held out.
2. **Labels** (cached under ``--work``, resumable: every step skips what a previous run finished):
   every ACRONYM file imported with its FleX labels (``acronym-flex-train``, ``acronym-flex-held``);
   ``--acronym-sample`` grasps of each file re-labelled by qdgset's MuJoCo trial
   (``acronym-qdg-train``, ``acronym-qdg-held``); a ``qdgset search`` of ``--train-budget`` trials
   on every training object (``search/``).
3. **Models**, the same learner four ways on the training objects: (a) qdgset's labels (the
   training searches and the re-labelled ACRONYM grasps), (b) FleX's labels of the ACRONYM training
   objects, (c) (a) subsampled to (b)'s number of training grasps, (d) (a)'s grasps and labels seen
   through one camera view per grasp (:mod:`qdgset.learn.views`) instead of the whole mesh.
4. **Scores** of the held-out grasps: ACRONYM's grasps against FleX's labels, the re-labelled sample
   against qdgset's robust label (and FleX's on the same grasps), and the valid trials of the
   held-out default searches against their robust label: ROC AUC and the precision of the top 10%,
   per object and pooled, the models side by side, and model (a) fed one view per grasp as well;
   then the same pooled, split by how much of the mesh's surface between the pads each grasp's
   view sees (half or more, less).
5. **Searches** of every held-out object with and without the prior (model (a)), ``--seeds``, one
   search of the largest of ``--budgets`` read at each (every simulated trial counted, re-trials
   included): robust voxels, trials to reach 100 and 300 robust voxels, CPU seconds (the prior's
   scoring shown beside them), and the robust voxels that the second engine (PyBullet, same
   protocol, nominal trial) also holds through both shakes.
6. **Label repeatability** (``--repeat-seeds N``, default 0: skipped): the held-out re-labelled
   sample judged again with N other seeds. Their agreement with the first labels, and the ROC AUC of
   their mean robust label as a score of the first labels: about what a model that knew each pose's
   chance of a robust label would reach, the ceiling of the scores against qdgset's labels.

Figures are printed, written to ``WORK/results.json`` and drawn in ``WORK/learn.png`` (ROC curves,
robust voxels against trials). Imports of the simulator, learner and files are made inside the
functions that need them: ``qdgset`` imports every bench module to build its parser.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from qdgset.bench.objects import acronym_dir, ycb_dir, ycb_masses
from qdgset.errors import ConfigError
from qdgset.sim.protocol import DEFAULT_PROTOCOL, get_protocol

#: Salt of the split's hash: changing it changes which objects are held out.
SPLIT_SALT = "qdgset-bench-learn/1"
HELD_OUT_SHARE = 0.25
#: Robust-voxel counts whose first trial count the bench reports.
REACH = (100, 300)
#: Re-trials per success when ACRONYM's grasps are re-labelled: the robust label reads the first 3
#: (the search's k of k), and re-trial noise is drawn per (seed, pose, re-trial), so the label is the
#: one the protocol's 10 would give, at a third of the simulation (``quality`` is then over 3).
RELABEL_DR = 3


def relabel_dr(protocol: str) -> int:
    """Re-trials per success that decide the protocol's robust label: 3 for k of k (RELABEL_DR),
    the sequential label's cap otherwise (its decisions never need more, docs/protocols.md)."""
    from qdgset.sim.protocol import get_protocol  # lazy: see the module docstring

    rule = get_protocol(protocol).label_rule()
    return RELABEL_DR if rule.kind == "k-of-k" else rule.trials_cap
#: The models trained, and (last) model (a) given one camera view per grasp instead of the mesh.
MODELS = ("a", "b", "c", "d", "a-view")
MODEL_NAMES = {"a": "(a) qdgset labels", "b": "(b) FleX labels", "c": "(c) qdgset labels, (b)'s count",
               "d": "(d) qdgset labels, one view", "a-view": "(a) scored on one view"}


def register(sub) -> None:
    p = sub.add_parser("learn", help="a grasp model on held-out ACRONYM and YCB objects, and the learned bootstrap")
    p.add_argument("--work", default="bench-learn", help="cache folder (datasets, searches, models; resumable)")
    p.add_argument("--acronym", default=None, help="ACRONYM folder (grasps/*.h5 + meshes/); default ../shared/acronym")
    p.add_argument("--no-ycb", action="store_true", help="leave the YCB scans out")
    p.add_argument("--acronym-sample", type=int, default=0,
                   help="ACRONYM grasps per file re-labelled by qdgset (default 0: all 2,000)")
    p.add_argument("--train-budget", type=int, default=3000, help="search trials per training object (default 3000)")
    p.add_argument("--budgets", default="3000,8000", help="held-out search checkpoints, trials (default 3000,8000)")
    p.add_argument("--seeds", default="0,1,2", help="held-out search seeds (default 0,1,2)")
    p.add_argument("--held-out-limit", type=int, default=0, help="search at most this many held-out objects (0: all)")
    p.add_argument("--arms", default="default,prior,filter",
                   help="held-out searches: default, prior (model (a) picks generation 0), filter (the prior, and "
                        "the model keeps the best quarter of 4x the offspring); default: all three")
    p.add_argument("--judge", choices=("pybullet", "none"), default="pybullet", help="second engine for robust voxels")
    p.add_argument("--prior-candidates", type=int, default=20_000, help="genomes the prior scores per search (default 20000)")
    p.add_argument("--max-trees", type=int, default=400, help="most trees per model (early stopping may stop sooner)")
    p.add_argument("--protocol", default=DEFAULT_PROTOCOL, help=f"trial protocol of qdgset's labels (default {DEFAULT_PROTOCOL})")
    p.add_argument("--seed", type=int, default=0, help="seed of the samples, the split inside training and the models")
    p.add_argument("--repeat-seeds", type=int, default=0,
                   help="judge the held-out re-labelled sample again with this many other seeds: how repeatable "
                        "qdgset's robust label is, the ceiling of a model's ROC AUC against it (default 0: skip)")
    p.set_defaults(func=run)


# ------------------------------------------------------------------------------------ objects


def object_id(name: str, source: str) -> str:
    """The id objects are split by: ACRONYM ``Category_id`` (its scales together), a YCB key itself."""
    return "_".join(name.split("_")[:2]) if source == "acronym" else name


def split_ids(ids_by_source: dict[str, list[str]], share: float = HELD_OUT_SHARE) -> set[str]:
    """Held-out ids: per source, the first ``share`` (rounded up; never all) by salted SHA-256 rank."""
    held: set[str] = set()
    for source, ids in sorted(ids_by_source.items()):
        ranked = sorted(set(ids), key=lambda i: hashlib.sha256(f"{SPLIT_SALT}:{source}:{i}".encode()).hexdigest())
        k = min(len(ranked) - 1, math.ceil(share * len(ranked))) if len(ranked) > 1 else 0
        held.update(ranked[:k])
    return held


def bench_objects(acronym: Path, ycb: bool) -> list[dict]:
    """Every object: name, source, id, side (train or held), and for YCB its mesh and mass."""
    objs = [{"name": f.stem, "source": "acronym", "file": str(f)} for f in sorted((acronym / "grasps").glob("*.h5"))]
    if ycb:
        masses = ycb_masses()
        objs += [{"name": k, "source": "ycb", "mesh": str(ycb_dir() / f"{k}.stl"), "mass": m}
                 for k, m in sorted(masses.items()) if (ycb_dir() / f"{k}.stl").exists()]
    if not objs:
        raise ConfigError(f"no ACRONYM grasp file under {acronym / 'grasps'} and no YCB object: nothing to benchmark")
    by: dict[str, list[str]] = {}
    for o in objs:
        o["id"] = object_id(o["name"], o["source"])
        by.setdefault(o["source"], []).append(o["id"])
    held = split_ids(by)
    for o in objs:
        o["side"] = "held" if o["id"] in held else "train"
    return objs


def _print_split(objs: list[dict]) -> None:
    for side in ("train", "held"):
        names = [o["name"] for o in objs if o["side"] == side]
        print(f"{'training' if side == 'train' else 'held-out'} objects ({len(names)}): {', '.join(names)}")


# ------------------------------------------------------------------------------------ labels


def _sample_file(src: str, out: Path, n: int, seed: int) -> Path:
    """An ACRONYM-layout copy of ``src`` holding ``n`` of its grasps (seeded by the file's name)."""
    import h5py

    dst = out / Path(src).name
    if dst.is_file():
        return dst
    out.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.partial-{os.getpid()}")
    with h5py.File(src, "r") as f, h5py.File(tmp, "w") as g:
        total = len(f["grasps/transforms"])
        key = hashlib.sha256(f"{seed}:{Path(src).stem}".encode()).digest()
        rows = np.sort(np.random.default_rng(int.from_bytes(key[:8], "little")).choice(total, min(n, total), replace=False))

        def copy(name: str, obj) -> None:
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                g.create_dataset(name, data=data[rows] if obj.shape[:1] == (total,) and name.startswith("grasps/") else data)
                g[name].attrs.update(dict(obj.attrs))

        f.visititems(copy)
    os.replace(tmp, dst)
    return dst


def import_labels(objs: list[dict], work: Path, args: argparse.Namespace) -> None:
    """The four ACRONYM datasets (FleX labels of every grasp; qdgset's of the sample), each side apart."""
    # lazy: see the module docstring
    from qdgset.dataset.acronym import import_acronym, sim_relabeler

    root = Path(args.acronym) if args.acronym else acronym_dir()
    for side in ("train", "held"):
        files = [o["file"] for o in objs if o["source"] == "acronym" and o["side"] == side]
        if not files:
            continue
        import_acronym(files, work / f"acronym-flex-{side}", mesh_root=root, keep_going=True)
        sample = [str(_sample_file(f, work / "acronym-sample", args.acronym_sample, args.seed)) for f in files] \
            if args.acronym_sample else files
        t0 = time.perf_counter()
        import_acronym(sample, work / f"acronym-qdg-{side}", mesh_root=root, keep_going=True,
                       relabel=sim_relabeler(args.protocol, seed=args.seed, dr=relabel_dr(args.protocol)), protocol=args.protocol,
                       progress=lambda line: print(f"  re-labelled {line} ({time.perf_counter() - t0:.0f} s)", flush=True))
    for o in objs:  # the ACRONYM objects' meshes (scaled to metres) and masses, as imported
        if o["source"] == "acronym":
            o.update(_imported(work / f"acronym-flex-{o['side']}", o["name"]))


def _imported(dataset: Path, name: str) -> dict:
    from qdgset.dataset.catalog import open_catalog  # lazy: see the module docstring

    with open_catalog(dataset) as cat:
        if name not in cat or cat.get(name).status != "done":
            return {"mesh": None, "mass": None}
        r = cat.get(name)
        return {"mesh": str(cat.absolute(r.mesh_file)), "mass": r.mass}


def training_searches(objs: list[dict], work: Path, args: argparse.Namespace) -> list[Path]:
    """A ``qdgset search`` of every training object (a grasp file each, reused when present)."""
    from qdgset.dataset.graspfile import read_run_attrs  # lazy: see the module docstring

    out = []
    for o in (o for o in objs if o["side"] == "train" and o.get("mesh")):
        path = work / "search" / f"{o['name']}.h5"
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            cmd = [sys.executable, "-m", "qdgset", "search", o["mesh"], "--budget", str(args.train_budget),
                   "--seed", str(args.seed), "--protocol", args.protocol, "--quiet", "--out", str(path)]
            if o.get("mass"):
                cmd[5:5] = ["--mass", repr(float(o["mass"]))]
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                print(f"  search of {o['name']} failed: {(done.stderr.strip().splitlines() or ['?'])[-1]}")
                continue
            print(f"  searched {o['name']} ({args.train_budget} trials, {time.perf_counter() - t0:.0f} s)", flush=True)
        budget = int(read_run_attrs(path).get("budget", -1))
        if budget != args.train_budget:
            raise ConfigError(f"{path}: a search of {budget} trials, not --train-budget {args.train_budget}; "
                              "use another --work folder or delete it")
        out.append(path)
    return out


# ------------------------------------------------------------------------------------ models


def train_models(work: Path, search_files: list[Path], args: argparse.Namespace) -> dict:
    """Models (a) to (d) (see the module docstring), each trained once and cached as a model file,
    and "a-view": model (a) itself fed one camera view per grasp (how a mesh-trained model fares on
    a camera's partial cloud)."""
    # lazy: see the module docstring
    from dataclasses import replace

    from qdgset.learn.features import FeatureSpec
    from qdgset.learn.model import GraspModel, load_model
    from qdgset.pipeline.training import train_model

    qdg = [str(p) for p in search_files] + [str(work / "acronym-qdg-train")]
    mesh, view = FeatureSpec(), FeatureSpec(input="view")
    plan = {"a": (qdg, "robust", None, mesh), "b": ([str(work / "acronym-flex-train")], "flex", None, mesh),
            "c": (qdg, "robust", "b", mesh), "d": (qdg, "robust", None, view)}
    models = {}
    for key, (inputs, label, match, spec) in plan.items():
        path = work / "models" / f"{key}.qdgm"
        if not path.is_file():
            cap = models[match].meta["train_grasps"] if match else None
            print(f"training model {MODEL_NAMES[key]} on {len(inputs)} inputs", flush=True)
            m = train_model(inputs, label=label, seed=args.seed, max_trees=args.max_trees, max_train_grasps=cap,
                            features=spec, log=lambda line: print(f"  {line}", flush=True))
            m.save(path)
        models[key] = load_model(path)
        meta = models[key].meta
        print(f"model {MODEL_NAMES[key]}: {meta['train_grasps']:,} training grasps, {meta['fit']['rounds']} trees, "
              f"validation ROC AUC {meta['fit']['val_auc'] or float('nan'):.3f}, "
              f"{sum(meta['seconds'].values()):.0f} s, {path.stat().st_size / 1e6:.2f} MB")
    a = models["a"]
    models["a-view"] = GraspModel(estimator=a.estimator, features=replace(a.features, input="view"), meta=a.meta)
    return models


# ------------------------------------------------------------------------------------ scores


def _file_features(path: Path, models: dict, gripper) -> tuple[np.ndarray, np.ndarray, object]:
    """:func:`_pose_scores` of a grasp file's poses, and the file's grasps."""
    # lazy: see the module docstring
    from qdgset.dataset.graspfile import read_grasp_file
    from qdgset.objects.load import load_object_mesh

    g = read_grasp_file(path)
    mesh, _ = load_object_mesh(g.mesh_path(), repair=False)
    if g.obj.scale != 1.0:
        mesh.apply_scale(g.obj.scale)
    return (*_pose_scores(mesh, g.transforms, models, gripper), g)


def _pose_scores(mesh, poses: np.ndarray, models: dict, gripper) -> tuple[np.ndarray, np.ndarray]:
    """Each model's P(robust) (models, N) of poses on a mesh, and (N,) the share of the mesh's
    surface between the pads that the pose's camera view sees (NaN where the mesh has none there,
    or without both a mesh and a view model)."""
    from qdgset.learn.views import grasp_features  # lazy: see the module docstring

    feats: dict = {}
    scores = []
    for m in models.values():
        key = tuple(sorted(m.features.to_dict().items()))
        if key not in feats:
            feats[key] = (m.features, grasp_features(mesh, gripper, m.features, poses))
        scores.append(m.score_features(feats[key][1]))
    by_input = {spec.input: (spec, X) for spec, X in feats.values()}
    visible = np.full(len(poses), np.nan)
    if {"mesh", "view"} <= set(by_input):
        (sm, Xm), (sv, Xv) = by_input["mesh"], by_input["view"]
        inside = Xm[:, sm.grid_size] > 0  # the between-pads area
        visible[inside] = Xv[inside, sv.grid_size] / Xm[inside, sm.grid_size]
    return np.stack(scores), visible


def metrics(y: np.ndarray, p: np.ndarray) -> dict:
    """ROC AUC (None with one class only) and the precision of the top 10% by score."""
    from sklearn.metrics import roc_auc_score  # lazy: see the module docstring

    y = np.asarray(y, dtype=np.int8)
    k = max(1, int(round(0.1 * len(y))))
    top = np.argsort(-np.asarray(p), kind="stable")[:k]
    return {"n": int(len(y)), "positives": int(y.sum()),
            "auc": float(roc_auc_score(y, p)) if 0 < y.sum() < len(y) else None,
            "precision_top10": float(y[top].mean()) if len(y) else None}


def score_held_out(work: Path, models: dict, held_samples: dict[str, dict]) -> tuple[dict, dict]:
    """Per evaluation set (see the module docstring): per-object and pooled metrics of every model."""
    # lazy: see the module docstring
    from qdgset.dataset.catalog import open_catalog
    from qdgset.grippers.load import load_gripper

    gripper = load_gripper("panda")
    sets: dict[str, list[tuple]] = {}  # set -> [(object, y, scores (M, N), the share one view sees (N,))]
    for ds, pairs in (("acronym-flex-held", [("acronym vs FleX", "flex")]),
                      ("acronym-qdg-held", [("acronym sample vs qdgset", "robust"), ("acronym sample vs FleX", "flex")])):
        if not (work / ds).is_dir():
            continue
        with open_catalog(work / ds) as cat:
            recs = [(r.name, cat.absolute(r.grasp_file)) for r in cat.objects(status="done")]
        for name, path in recs:
            s, vis, g = _file_features(path, models, gripper)
            for set_name, label in pairs:
                y = g.robust if label == "robust" else np.asarray(g.extra_qualities["acronym/object_in_gripper"]) > 0
                sets.setdefault(set_name, []).append((name, np.asarray(y, np.int8), s, vis))
    for name, smp in sorted(held_samples.items()):
        s, vis = _pose_scores(_mesh(smp["mesh"]), smp["poses"], models, gripper)
        sets.setdefault("held-out searches vs qdgset", []).append((name, smp["robust"].astype(np.int8), s, vis))
    out: dict = {}
    for set_name, rows in sets.items():
        out[set_name] = {}
        for i, key in enumerate(models):
            per = {r[0]: metrics(r[1], r[2][i]) for r in rows}
            pooled = metrics(np.concatenate([r[1] for r in rows]), np.concatenate([r[2][i] for r in rows]))
            out[set_name][key] = {"pooled": pooled, "objects": per}
    return out, sets


def view_split(sets: dict, models: dict) -> dict:
    """Per evaluation set, pooled ROC AUC of every model on the grasps whose camera view sees at
    least half of the mesh's surface between the pads, and on those whose view sees less: where a
    view model loses against the mesh model."""
    out: dict = {}
    for set_name, rows in sets.items():
        y = np.concatenate([r[1] for r in rows])
        vis = np.concatenate([r[3] for r in rows])
        if np.isnan(vis).all():
            continue
        scores = np.concatenate([r[2] for r in rows], axis=1)  # (models, N)
        out[set_name] = {}
        for part, mask in (("sees half or more", vis >= 0.5), ("sees less than half", vis < 0.5)):
            m = {key: metrics(y[mask], scores[i, mask])["auc"] for i, key in enumerate(models)}
            out[set_name][part] = {"n": int(mask.sum()), "share": float(mask.mean()), "auc": m}
    return out


def _mesh(path: str):
    from qdgset.objects.load import load_object_mesh  # lazy: see the module docstring

    return load_object_mesh(path, repair=False)[0]


def label_repeatability(work: Path, args: argparse.Namespace) -> dict | None:
    """The held-out re-labelled sample judged again with ``args.repeat_seeds`` other seeds (cached
    in ``WORK/repeat-N.json``): per object and pooled, the share of labels the other seeds repeat
    and the ROC AUC of their mean robust label against the first seed's."""
    # lazy: see the module docstring
    from qdgset.dataset.acronym import sim_relabeler
    from qdgset.dataset.catalog import open_catalog
    from qdgset.dataset.graspfile import read_grasp_file

    n = int(args.repeat_seeds)
    if n <= 0 or not (work / "acronym-qdg-held").is_dir():
        return None
    path = work / f"repeat-{n}.json"
    if path.is_file():
        return json.loads(path.read_text())
    seeds = [args.seed + 1 + i for i in range(n)]
    with open_catalog(work / "acronym-qdg-held") as cat:
        recs = [(r.name, cat.absolute(r.grasp_file)) for r in cat.objects(status="done")]
    first, mean, per = [], [], {}
    for name, grasp_path in recs:
        g = read_grasp_file(grasp_path)
        again = np.stack([np.asarray(sim_relabeler(args.protocol, seed=s, dr=relabel_dr(args.protocol))(
            g.mesh_path(), g.transforms, g.obj.mass)["robust"], dtype=np.int8) for s in seeds])
        y, m = np.asarray(g.robust, dtype=np.int8), again.mean(axis=0)
        per[name] = {**metrics(y, m), "agreement": float((again == y).mean())}
        first.append(y)
        mean.append(m)
        print(f"  {name}: re-judged with seeds {seeds}, agreement {per[name]['agreement']:.3f}", flush=True)
    y, m = np.concatenate(first), np.concatenate(mean)
    out = {"seeds": seeds, "pooled": {**metrics(y, m), "agreement": float(np.mean([v["agreement"] for v in per.values()]))},
           "objects": per}
    path.write_text(json.dumps(out, indent=1, default=float))
    return out


# ------------------------------------------------------------------------------------ searches


def reach(res, counts=REACH) -> dict:
    """Trials spent when the archive first held ``n`` robust voxels (None: never), for each ``n``."""
    s = res.samples
    cum = np.cumsum(s["trials"])
    cells = res.archive.index_of(s["poses"][:, :3, 3])
    rob = np.flatnonzero((s["labels"]["robust"] == 1) & (cells >= 0))
    _, first = np.unique(cells[rob], return_index=True)
    order = np.sort(rob[first])  # the row that first made each voxel robust, in log order
    return {str(n): (int(cum[order[n - 1]]) if len(order) >= n else None) for n in counts}


_PREPARED: dict = {}


def held_out_order(held: list[dict]) -> list[dict]:
    """Held-out objects in the order they are searched: one object per id, taking the sources in
    turn, before the second scale of an id, so that ``--held-out-limit N`` keeps them diverse."""
    rounds: dict[tuple[int, str], list[dict]] = {}
    seen: dict[str, int] = {}
    for o in held:
        k = seen.get(o["id"], 0)
        seen[o["id"]] = k + 1
        rounds.setdefault((k, o["source"]), []).append(o)
    out = []
    for k in sorted({k for k, _ in rounds}):
        queues = [list(v) for (kk, _), v in sorted(rounds.items()) if kk == k]
        while any(queues):
            out += [q.pop(0) for q in queues if q]
    return out


def held_out_search(o: dict, arm: str, seed: int, model, args: argparse.Namespace, budgets: list[int]) -> dict:
    """One search of a held-out object (``arm``: "default" or "prior") read at every checkpoint."""
    # lazy: see the module docstring
    from qdgset.bench.search import checkpoint_figures, first_judged
    from qdgset.objects.prepare import prepare_object
    from qdgset.search.methods import DEFAULT_METHOD, build_search
    from qdgset.sim.trial import Evaluator

    if _PREPARED.get("name") != o["name"]:  # the same object's runs follow each other
        _PREPARED.update(name=o["name"], obj=prepare_object(o["mesh"], mass=o.get("mass"), name=o["name"]))
    obj = _PREPARED["obj"]
    ev = Evaluator(obj, args.protocol, threads=1)
    t0 = time.process_time()
    init, info = None, None
    if arm in ("prior", "filter"):
        from qdgset.search.prior import PRIOR_FILTER_FACTOR, PriorFilter, prior_population  # lazy: see the module docstring

        init, info = prior_population(model, ev, DEFAULT_METHOD, candidates=args.prior_candidates, seed=seed)
    search = build_search(DEFAULT_METHOD, ev, budget=max(budgets), seed=seed, initial_genomes=init)
    if arm == "filter":
        search.scheduler = PriorFilter(search.scheduler, model, ev, factor=PRIOR_FILTER_FACTOR)
    res = search.run()
    cpu = time.process_time() - t0
    if arm == "filter":
        info = {**info, "filter_cpu_s": search.scheduler.cpu_s, "filter_scored": search.scheduler.scored}
    robust_judged = None
    if args.judge != "none":
        from qdgset.sim.pybullet_engine import PyBulletEvaluator  # here: PyBullet is an optional extra

        poses = res.samples["poses"]
        cells = res.archive.index_of(poses[:, :3, 3])
        robust_judged, _ = first_judged(PyBulletEvaluator(obj, args.protocol), poses, cells,
                                        res.samples["labels"]["robust"] == 1, seed)
    valid = res.samples["labels"]["valid"] == 1
    return {"object": o["name"], "arm": arm, "seed": seed, "cpu_s": cpu, "prior": info,
            "checkpoints": checkpoint_figures(res, budgets, None, robust_judged), "reach": reach(res),
            "curve": [[h.evaluations_total, h.robust] for h in res.history],
            "samples": {"poses": res.samples["poses"][valid], "robust": res.samples["labels"]["robust"][valid]}}


def held_out_searches(objs: list[dict], model, work: Path, args: argparse.Namespace) -> tuple[list[dict], dict]:
    """Every held-out search (cached one JSON per run; the default arm's valid trials as .npz)."""
    budgets = sorted(int(b) for b in args.budgets.split(","))
    seeds = [int(s) for s in args.seeds.split(",")]
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    if "default" not in arms or not set(arms) <= {"default", "prior", "filter"}:
        raise ConfigError(f"--arms must list default and any of prior, filter; got {args.arms!r}")
    held = held_out_order([o for o in objs if o["side"] == "held" and o.get("mesh")])
    if args.held_out_limit:
        held = held[: args.held_out_limit]
    records, samples = [], {}
    for o in held:
        for seed in seeds:
            for arm in arms:
                path = work / "held" / f"{o['name']}__{arm}__s{seed}.json"
                npz = path.with_suffix(".npz")
                if not path.is_file():
                    t0 = time.perf_counter()
                    rec = held_out_search(o, arm, seed, model, args, budgets)
                    smp = rec.pop("samples")
                    path.parent.mkdir(parents=True, exist_ok=True)
                    np.savez_compressed(npz, poses=smp["poses"], robust=smp["robust"])
                    path.write_text(json.dumps({**rec, "budgets": budgets}))
                    cp = rec["checkpoints"][-1]
                    print(f"  {o['name']} {arm} seed {seed}: {cp['robust']} robust voxels at {cp['trials']} trials "
                          f"({time.perf_counter() - t0:.0f} s)", flush=True)
                rec = json.loads(path.read_text())
                if rec.get("budgets") != budgets:
                    raise ConfigError(f"{path}: made with budgets {rec.get('budgets')}, not {budgets}; "
                                      "use another --work folder or delete it")
                records.append(rec)
                if arm == "default" and seed == seeds[0]:
                    z = np.load(npz, allow_pickle=False)
                    samples[o["name"]] = {"mesh": o["mesh"], "poses": z["poses"], "robust": z["robust"]}
    return records, samples


# ------------------------------------------------------------------------------------ summary


def _mean(vals: list) -> float | None:
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def summarise_searches(records: list[dict]) -> dict:
    """Per held-out object and budget: robust voxels of both arms (mean over seeds) and their ratio,
    trials to reach each of :data:`REACH` robust voxels, CPU seconds, the second engine's share."""
    per: dict = {}
    for r in records:
        per.setdefault(r["object"], {}).setdefault(r["arm"], []).append(r)
    out: dict = {"objects": {}, "budgets": {}}
    budgets = records[0]["budgets"] if records else []
    for name, arms in sorted(per.items()):
        row: dict = {}
        for arm, rs in arms.items():
            row[arm] = {
                "robust": {str(b): _mean([c["robust"] for x in rs for c in x["checkpoints"] if c["budget"] == b])
                           for b in budgets},
                "reach": {str(n): _mean([x["reach"][str(n)] for x in rs]) for n in REACH},
                "reached": {str(n): sum(x["reach"][str(n)] is not None for x in rs) for n in REACH},
                "cpu_s": _mean([x["cpu_s"] for x in rs]),
                "prior_cpu_s": _mean([(x["prior"] or {}).get("cpu_s") for x in rs]),
                "judged_share": _mean([c["robust_judged"] / c["robust"] for x in rs for c in x["checkpoints"][-1:]
                                       if c.get("robust_judged") is not None and c["robust"]]),
                "seeds": len(rs),
            }
        d = row.get("default")
        row["ratio"], row["reach_ratio"] = {}, {}
        for arm, p in row.items():
            if arm in ("default", "ratio", "reach_ratio") or not d:
                continue
            row["ratio"][arm] = {b: (p["robust"][b] / d["robust"][b] if d["robust"][b] else None) for b in map(str, budgets)}
            row["reach_ratio"][arm] = {n: (d["reach"][n] / p["reach"][n] if d["reach"][n] and p["reach"][n] else None)
                                       for n in map(str, REACH)}
        out["objects"][name] = row
    arms = sorted({a for r in out["objects"].values() for a in r["ratio"]})
    for arm in arms:
        rows = [r for r in out["objects"].values() if arm in r["ratio"]]
        for b in map(str, budgets):
            ratios = [r["ratio"][arm][b] for r in rows if r["ratio"][arm][b] is not None]
            out["budgets"].setdefault(arm, {})[b] = {"mean_ratio": _mean(ratios), "min_ratio": min(ratios) if ratios else None}
        for n in map(str, REACH):
            out.setdefault("reach_mean_ratio", {}).setdefault(arm, {})[n] = _mean(
                [r["reach_ratio"][arm][n] for r in rows if r["reach_ratio"][arm][n]])
    return out


def _f(v, fmt="{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def print_scores(scores: dict) -> None:
    print("\nheld-out grasps: ROC AUC / precision of the top 10% (pooled over objects)")
    print(f"{'evaluation set':32s} " + "  ".join(f"{MODEL_NAMES[k]:>32s}" for k in MODELS))
    for set_name, by_model in scores.items():
        cells = [f"{_f(by_model[k]['pooled']['auc'])} / {_f(by_model[k]['pooled']['precision_top10'])}"
                 for k in MODELS if k in by_model]
        n = by_model["a"]["pooled"]["n"]
        print(f"{set_name + f' ({n:,})':32s} " + "  ".join(f"{c:>32s}" for c in cells))


def print_view_split(split: dict) -> None:
    print("\none camera view per grasp, by how much of the mesh's surface between the pads it sees: pooled ROC AUC")
    for set_name, parts in split.items():
        for part, v in parts.items():
            aucs = ", ".join(f"{MODEL_NAMES[k]} {_f(a)}" for k, a in v["auc"].items() if k in ("a", "d", "a-view"))
            print(f"  {set_name}, view {part} ({v['n']:,}, {v['share']:.0%}): {aucs}")


def print_searches(summary: dict) -> None:
    print("\nheld-out searches, default method against the learned bootstrap (mean over seeds)")
    for name, row in summary["objects"].items():
        d = row.get("default")
        if not d:
            continue
        print(f"  {name}: default: robust voxels {_arm_line(d)}")
        for arm in row["ratio"]:
            p = row[arm]
            ratio = " ".join(f"{_f(r, '{:.2f}')}x" for r in row["ratio"][arm].values())
            print(f"  {'':{len(name)}s}  {arm}: robust voxels {_arm_line(p)}; ratio {ratio} "
                  f"(prior scoring {_f(p.get('prior_cpu_s'), '{:.1f}')} s CPU)")
    for arm, by_budget in summary["budgets"].items():
        for b, v in by_budget.items():
            print(f"  {arm} at {b} trials: mean ratio {_f(v['mean_ratio'], '{:.2f}')}x, lowest {_f(v['min_ratio'], '{:.2f}')}x")
        for n, v in summary["reach_mean_ratio"][arm].items():
            print(f"  {arm}: trials to {n} robust voxels, default over {arm}: mean {_f(v, '{:.2f}')}x")


def _arm_line(a: dict) -> str:
    cps = " ".join(f"@{b}: {_f(v, '{:.0f}')}" for b, v in a["robust"].items())
    reach = " ".join(f"{n}: {_f(a['reach'][n], '{:.0f}')} ({a['reached'][n]}/{a['seeds']})" for n in a["reach"])
    return (f"{cps}; trials to reach {reach}; PyBullet holds {_f(a.get('judged_share'), '{:.0%}')}; "
            f"CPU {_f(a.get('cpu_s'), '{:.0f}')} s")


def plot(sets: dict, records: list[dict], path: Path) -> None:
    """ROC curves of the pooled held-out grasps (two label sets) and robust voxels against trials."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.metrics import roc_curve

    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    for ax, set_name in zip(axes[:2], ("acronym vs FleX", "acronym sample vs qdgset")):
        rows = sets.get(set_name, [])
        if rows:
            y = np.concatenate([r[1] for r in rows])
            for i, key in enumerate(MODELS):
                fpr, tpr, _ = roc_curve(y, np.concatenate([r[2][i] for r in rows]))
                ax.plot(fpr, tpr, label=MODEL_NAMES[key])
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set(title=f"held-out ACRONYM grasps, {set_name.split(' vs ')[1]} labels", xlabel="false positive rate",
               ylabel="true positive rate")
        ax.legend(loc="lower right")
    colours = {"default": "tab:gray", "prior": "tab:red", "filter": "tab:blue"}
    for r in records:
        c = np.array(r["curve"], float).reshape(-1, 2)
        axes[2].plot(c[:, 0], c[:, 1], color=colours[r["arm"]], alpha=0.6, lw=1)
    for arm in sorted({r["arm"] for r in records}):
        axes[2].plot([], [], color=colours[arm], label=f"{arm} search")
    axes[2].set(title="held-out objects: robust voxels against trials", xlabel="simulated trials (re-trials counted)",
                ylabel="robust voxels")
    axes[2].legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: Settings the cached datasets, searches and models depend on: a work folder keeps one set of them.
CACHE_KEYS = ("acronym_sample", "train_budget", "protocol", "seed", "max_trees", "prior_candidates", "no_ycb")


def check_work(work: Path, args: argparse.Namespace) -> None:
    """Record the cache's settings in ``WORK/settings.json``; ConfigError where they differ."""
    path = work / "settings.json"
    now = {k: getattr(args, k) for k in CACHE_KEYS}
    if path.is_file():
        then = json.loads(path.read_text())
        diff = [k for k in CACHE_KEYS if k in then and then[k] != now[k]]
        if diff:
            raise ConfigError(f"{work} was made with " + ", ".join(f"--{k.replace('_', '-')} {then[k]}" for k in diff)
                              + "; use another --work folder or the same settings")
    work.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(now, indent=1))


def run(args: argparse.Namespace) -> int:
    get_protocol(args.protocol)
    for flag in ("acronym_sample", "held_out_limit"):
        if getattr(args, flag) < 0:
            raise ConfigError(f"--{flag.replace('_', '-')} must be at least 0")
    if args.train_budget < 1:
        raise ConfigError("--train-budget must be at least 1")
    work = Path(args.work)
    check_work(work, args)
    acronym = Path(args.acronym) if args.acronym else acronym_dir()
    objs = bench_objects(acronym, ycb=not args.no_ycb)
    _print_split(objs)
    t0 = time.perf_counter()
    print("labels: ACRONYM imports and qdgset's re-labelling", flush=True)
    import_labels(objs, work, args)
    print("labels: searches of the training objects", flush=True)
    files = training_searches(objs, work, args)
    models = train_models(work, files, args)
    print("held-out searches with and without the prior (model (a))", flush=True)
    records, samples = held_out_searches(objs, models["a"], work, args)
    scores, sets = score_held_out(work, models, samples)
    summary = summarise_searches(records)
    print_scores(scores)
    split = view_split(sets, models)
    print_view_split(split)
    print_searches(summary)
    repeat = label_repeatability(work, args)
    if repeat is not None:
        r = repeat["pooled"]
        print(f"\nqdgset's robust label judged again with seeds {repeat['seeds']} (the held-out ACRONYM grasps qdgset "
              f"labelled, {r['n']:,}): {r['agreement']:.1%} of labels repeated; ROC AUC of their mean against the "
              f"first labels {_f(r['auc'])} (about the most a model of this label can reach)")
    result = {"split": {o["name"]: o["side"] for o in objs}, "settings": {k: v for k, v in vars(args).items() if k != "func"},
              "models": {k: {kk: m.meta[kk] for kk in ("train_grasps", "val_grasps", "fit", "seconds", "train_objects")}
                         for k, m in models.items() if k != "a-view"},
              "scores": scores, "view_split": split, "searches": summary, "label_repeatability": repeat,
              "wall_s": time.perf_counter() - t0}
    (work / "results.json").write_text(json.dumps(result, indent=1, default=float))
    plot(sets, records, work / "learn.png")
    print(f"\nwrote {work / 'results.json'} and {work / 'learn.png'}")
    return 0
