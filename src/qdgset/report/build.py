"""``qdgset report DATASET``: PNG figures and one self-contained HTML page about a dataset.

The page embeds every figure as a base64 PNG and uses no scripts, fonts or styles from elsewhere:
it opens offline, can be mailed, and stays readable after the dataset moves.
"""

from __future__ import annotations

import base64
import html
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from qdgset import __version__
from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import read_grasp_file
from qdgset.dataset.views import read_views, view_sample
from qdgset.report import figures as F
from qdgset.report.data import (
    DatasetSummary,
    ObjectStats,
    collect,
    load_mesh_arrays,
    load_object,
    read_descriptors,
    recorded_transfer_threshold,
)
from qdgset.report.render import default_indices
from qdgset.report.shape import GraspShapes

REPORT_DIR = "report"
#: The protocol family of multi-finger hand files (docs/protocols.md, "Hands"): objects with a hand figure.
HAND_PROTOCOL = "qdg-hand"
#: Hand figures drawn at most, and grasps per figure.
MAX_HAND_OBJECTS = 4
HAND_GRASPS = 3
#: The paper's criterion: a transfer succeeds when at least 500 grasps carry over.
DEFAULT_TRANSFER_THRESHOLD = 500
HTML_NAME = "index.html"


@dataclass
class FigureEntry:
    key: str
    title: str
    caption: str
    path: Path


def _archive_choice(s: DatasetSummary, max_n: int) -> list[ObjectStats]:
    """Objects for archive maps: groups of a core object followed by up to 3 of its augmentations
    (the paper's transfer figure), taking the sources in turn, then other objects in catalog order."""
    done = [o for o in s.done() if (o.record.successes or 0) > 0 and o.grasp_path is not None and o.error is None]
    augs: dict[str, list[ObjectStats]] = {}
    for o in done:
        if o.augmented:
            augs.setdefault(o.record.core_object, []).append(o)
    queues: dict[str, list[list[ObjectStats]]] = {}
    for o in done:
        if not o.augmented:
            queues.setdefault(o.source, []).append([o] + augs.get(o.name, [])[:3])
    for q in queues.values():
        q.sort(key=lambda grp: -len(grp))  # cores with augmentations first
    chosen: list[ObjectStats] = []
    while len(chosen) < max_n and any(queues.values()):
        for src in sorted(queues):
            if queues[src] and len(chosen) < max_n:
                chosen.extend(queues[src].pop(0)[: max_n - len(chosen)])
    for o in done:
        if len(chosen) >= max_n:
            break
        if o not in chosen:
            chosen.append(o)
    return chosen


def _view_figures(s: DatasetSummary, out: Path, *, max_objects: int) -> list[FigureEntry]:
    """A camera-views figure for the first objects that have views (docs/observations.md)."""
    entries = []
    for o in [o for o in s.objects if o.record.views_file and o.grasp_path is not None][:max_objects]:
        try:
            views = read_views(s.root / o.record.views_file)
            g = read_grasp_file(o.grasp_path)
            picks = range(min(3, len(views)))
            samples = [{**view_sample(g.transforms, views, v), "view": v} for v in picks]
            shapes = GraspShapes.of(g)
            _note(s, o, shapes.note)
            fig = F.camera_views(o.name, samples, np.flatnonzero(g.robust), shapes=shapes,
                                 subtitle=f"{len(views)} views, {views.intrinsics.width}x{views.intrinsics.height}")
        except Exception as exc:  # noqa: BLE001 - one object's figure never stops the report
            s.warnings.append(f"{o.name}: camera views skipped ({type(exc).__name__}: {exc})")
            continue
        path = out / f"views_{_safe_file(o.name)}.png"
        F.save(fig, path)
        entries.append(FigureEntry(f"views_{o.name}", f"{o.name}: camera views",
                                   "depth images with the pad centres of robust grasps (red), and the partial "
                                   "point clouds from the side with those grasps", path))
    return entries


def _note(s: DatasetSummary, o: ObjectStats, note: str | None) -> None:
    """Say once per object why its grasps are not drawn as its hand."""
    msg = f"{o.name}: {note}"
    if note and msg not in s.warnings:
        s.warnings.append(msg)


def _is_hand(o: ObjectStats) -> bool:
    """A finished object searched with a multi-finger hand, from its catalog row (its protocol)."""
    return (o.record.protocol or "").startswith(HAND_PROTOCOL) and (o.record.successes or 0) > 0 \
        and o.grasp_path is not None and o.error is None


def _hand_figures(s: DatasetSummary, out: Path, *, max_objects: int, per_object: int = HAND_GRASPS) -> list[FigureEntry]:
    """For the first objects searched with a hand: its best grasps, the hand drawn where its joints
    came to rest (docs/file-format.md "Hands"; :mod:`qdgset.report.shape`)."""
    entries = []
    for o in [o for o in s.done() if _is_hand(o)][:max_objects]:
        try:
            og = load_object(o.grasp_path)
            if og.grasps.hand is None:
                continue
            shapes = og.shapes
            rows = default_indices(og, per_object)
            lab = og.grasps.labels
            names = og.grasps.hand["synergy_names"]
            labels = [f"#{r} {names[int(og.grasps.hand['synergy'][r])]}, quality "
                      + ("n/a" if not np.isfinite(lab["quality"][r]) else f"{lab['quality'][r]:.2f}")
                      + (", robust" if lab["robust"][r] else "") for r in rows]
            hand = getattr(shapes.spec, "name", None) or og.grasps.gripper_type
            fig = F.grasps_on_object(o.name, og.vertices, og.faces, [shapes.shape(r) for r in rows],
                                     og.grasps.transforms[rows], labels, subtitle=f"hand {hand}", note=shapes.note)
        except Exception as exc:  # noqa: BLE001 - one object's figure never stops the report
            s.warnings.append(f"{o.name}: hand figure skipped ({type(exc).__name__}: {exc})")
            continue
        _note(s, o, shapes.note)
        path = out / f"hand_{_safe_file(o.name)}.png"
        F.save(fig, path)
        caption = (f"the {len(rows)} best grasps of hand {hand} (robust first, then by quality, each apart from the "
                   "others), the hand's collision geometry at the joints where it came to rest (grasp_qpos), "
                   "placed at the grasp's T_object_G; + marks the grasp frame's origin")
        if shapes.note:
            caption = f"the {len(rows)} best grasps of hand {hand}: {shapes.note}"
        entries.append(FigureEntry(f"hand_{o.name}", f"{o.name}: the hand at its grasps", caption, path))
    return entries


def _safe_file(name: str) -> str:
    return "".join(c if c.isalnum() or c in "._-+" else "_" for c in name)


def build_report(
    dataset_dir: str | os.PathLike,
    out_dir: str | os.PathLike | None = None,
    *,
    transfer_threshold: int | None = None,
    max_archives: int = 12,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Write the figures and ``index.html`` of a dataset's report into ``out_dir`` (default
    ``DATASET/report``); return the HTML path.

    ``transfer_threshold`` defaults to the one the generating run recorded in the catalog, else 500.
    """
    t_start = time.perf_counter()
    root = Path(dataset_dir)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset folder")
    if transfer_threshold is not None and transfer_threshold < 1:
        raise DatasetError(f"the transfer threshold must be at least 1 grasp, got {transfer_threshold}")
    out = Path(out_dir) if out_dir is not None else root / REPORT_DIR
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DatasetError(f"{out}: cannot create the report folder ({exc})") from exc
    say = log or (lambda _msg: None)
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    s = collect(root)
    timings["read"] = time.perf_counter() - t0
    say(f"read {len(s.objects)} objects in {timings['read']:.1f} s")
    if transfer_threshold is None:
        transfer_threshold = recorded_transfer_threshold(s) or DEFAULT_TRANSFER_THRESHOLD

    entries: list[FigureEntry] = []

    def add(key: str, title: str, caption: str, make: Callable[[], Any]) -> None:
        t = time.perf_counter()
        fig = make()
        path = out / f"{key}.png"
        F.save(fig, path)
        timings[key] = time.perf_counter() - t
        entries.append(FigureEntry(key, title, caption, path))

    add("objects_per_source", "Objects per source",
        "Objects registered in the catalog per source, core and augmented (labels: total, and done/failed "
        "where not all are done).", lambda: F.objects_per_source(s))
    add("core_vs_augmented", "Core vs augmented share",
        "Share of core (original) and augmented (anisotropically scaled) objects, overall and per source.",
        lambda: F.core_vs_augmented(s))
    add("object_sizes", "Object sizes",
        "Bounding-box diagonal of every object (log scale) before and after rescaling, per source "
        "(-aug: augmented objects). 'Before' exists only where the catalog records a rescale factor.",
        lambda: F.object_sizes(s))
    add("grasps_per_object", "Grasps per object",
        "Successful, robust (held through both shakes) and stored grasps per finished object, per source.",
        lambda: F.grasps_per_object(s))
    add("quality_core_vs_augmented", "Quality distributions, core vs augmented",
        "Distribution of the domain-randomisation quality of the successful grasps, core objects against "
        "their augmentations, per source (grasps with unmeasured quality are left out).",
        lambda: F.quality_core_vs_augmented(s))
    add("hold_core_vs_augmented", "Hold estimates, core vs augmented",
        "Distribution of the hold estimates of the successful grasps (hold_estimate: the posterior mean of a "
        "grasp's probability to hold under the randomised re-trials, the robust label's evidence, "
        "docs/protocols.md), core objects against their augmentations, per source. Grasps without re-trials "
        "(NaN) are left out; grasp files written before qdg-shake@4 carry no hold estimates: "
        "'not recorded'.",
        lambda: F.hold_core_vs_augmented(s))
    add("transfer_success", "Transfer success",
        f"A transfer (core object's grasps re-evaluated on an augmented object) is successful when at least "
        f"{transfer_threshold} grasps succeed on the augmented object. Right: successes per augmented object; "
        "left: per core object, the share of its augmentations with a successful transfer.",
        lambda: F.transfer_success(s, transfer_threshold))
    add("sample_efficiency", "Sample efficiency",
        "Left: robust grasps against simulated trials during the search, per object (thin; an even sample of "
        f"{F.MAX_THIN_LINES} objects per kind where there are more) and the median of every object (thick), "
        "from the per-generation history where recorded. Right: trials per robust grasp at the end of each "
        "object's run (every simulated trial counted, DR re-trials included; in brackets the reference's "
        "valid-first count).",
        lambda: F.sample_efficiency(s))

    archives: list[FigureEntry] = []
    t = time.perf_counter()
    for o in _archive_choice(s, max_archives):
        try:
            d, q, succ, mesh_file, scale = read_descriptors(o.grasp_path)
        except Exception as exc:  # noqa: BLE001
            s.warnings.append(f"{o.name}: archive map skipped ({type(exc).__name__}: {exc})")
            continue
        verts = faces = None
        mesh = Path(mesh_file)
        mesh = mesh if mesh.is_absolute() else (o.grasp_path.parent / mesh).resolve()
        try:
            verts, faces = load_mesh_arrays(mesh, scale)
        except DatasetError as exc:
            s.warnings.append(f"{o.name}: archive map without mesh outline ({exc})")
        sub = f"augmentation of {o.record.core_object}" if o.augmented else f"core object, source {o.source}"
        fig = F.archive_map(o.name, d[succ], q[succ], verts, faces, subtitle=sub)
        path = out / f"archive_{_safe_file(o.name)}.png"
        F.save(fig, path)
        archives.append(FigureEntry(f"archive_{o.name}", o.name, sub, path))
    timings["archives"] = time.perf_counter() - t
    t = time.perf_counter()
    view_figs = _view_figures(s, out, max_objects=4)
    timings["views"] = time.perf_counter() - t
    t = time.perf_counter()
    hand_figs = _hand_figures(s, out, max_objects=MAX_HAND_OBJECTS)
    timings["hands"] = time.perf_counter() - t

    html_path = out / HTML_NAME
    total = time.perf_counter() - t_start
    timings["total"] = total
    _write_summary_json(out / "summary.json", s, entries, archives + view_figs + hand_figs, timings, transfer_threshold)
    html_path.write_text(_html(s, entries, archives, transfer_threshold, total, view_figs, hand_figs), encoding="utf-8")
    timings["total"] = time.perf_counter() - t_start
    say(f"report written in {timings['total']:.1f} s")
    return html_path


# --------------------------------------------------------------------------------------------
# Numbers
# --------------------------------------------------------------------------------------------
def _totals(s: DatasetSummary) -> dict[str, Any]:
    objs = s.objects
    done = s.done()
    status = {k: sum(o.record.status == k for o in objs) for k in ("pending", "running", "done", "failed")}
    return {
        "objects": len(objs),
        "core": sum(not o.augmented for o in objs),
        "augmented": sum(o.augmented for o in objs),
        **status,
        "grasps": int(sum(o.record.grasps or 0 for o in done)),
        "successes": int(sum(o.record.successes or 0 for o in done)),
        "robust": int(sum(o.record.robust or 0 for o in done)),
        "evaluations": int(sum(o.record.evaluations or 0 for o in done)),
        "sources": s.sources(),
        "objects_with_history": sum(o.history is not None for o in done),
        "objects_with_hold_estimates": sum(o.hold_n > 0 for o in done),
        "objects_hold_unknown": sum(o.hold_unknown for o in done),
    }


def _write_summary_json(path: Path, s: DatasetSummary, entries, archives, timings, threshold) -> None:
    aug = [o for o in s.done() if o.augmented]
    vals = [o.transfer_successes if o.transfer_successes is not None else (o.record.successes or 0) for o in aug]
    data = {
        "dataset": str(s.root),
        "generated_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "totals": _totals(s),
        "transfer": {
            "threshold": threshold,
            "augmented_done": len(aug),
            "successful": int(sum(v >= threshold for v in vals)),
        },
        "figures": [e.path.name for e in entries] + [a.path.name for a in archives],
        "warnings": s.warnings,
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
    }
    path.write_text(json.dumps(data, indent=2, sort_keys=True), encoding="utf-8")


# --------------------------------------------------------------------------------------------
# HTML
# --------------------------------------------------------------------------------------------
_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 2em auto; max-width: 1200px;
       color: #222; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.25em; margin-top: 1.8em; border-bottom: 1px solid #ddd; }
.meta { color: #666; font-size: 0.9em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.6em 0; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; } th { background: #f3f3f3; }
td.l, th.l { text-align: left; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.88em; color: #444; max-width: 70em; }
.grid { display: flex; flex-wrap: wrap; gap: 1em; } .grid figure { flex: 1 1 100%; }
.warn { color: #8a4b00; font-size: 0.88em; } code { background: #f5f5f5; padding: 0 3px; }
nav a { margin-right: 1em; }
"""


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(alt)}">'


def _table(headers: list[str], rows: list[list[Any]], left: int = 1) -> str:
    def cell(tag: str, i: int, v: Any) -> str:
        cls = ' class="l"' if i < left else ""
        return f"<{tag}{cls}>{html.escape(str(v))}</{tag}>"

    head = "".join(cell("th", i, h) for i, h in enumerate(headers))
    body = "".join("<tr>" + "".join(cell("td", i, v) for i, v in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _html(s: DatasetSummary, entries: list[FigureEntry], archives: list[FigureEntry], threshold: int,
          elapsed: float, views: list[FigureEntry] = (), hands: list[FigureEntry] = ()) -> str:

    esc = html.escape
    tot = _totals(s)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>qdgset report: {esc(s.root.name)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>qdgset dataset report: {esc(s.root.name)}</h1>",
        f'<p class="meta">{esc(str(s.root.resolve()))} &middot; generated '
        f'{esc(datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))} by qdgset {esc(__version__)} '
        f"in {elapsed:.1f} s</p>",
        "<nav>" + "".join(f'<a href="#{esc(e.key)}">{esc(e.title)}</a>' for e in entries)
        + ('<a href="#archives">Archive maps</a>' if archives else "")
        + ('<a href="#views">Camera views</a>' if views else "") + ('<a href="#hands">Hands</a>' if hands else "")
        + '<a href="#notes">Notes</a></nav>',
        "<h2>Summary</h2>",
        _table(
            ["objects", "core", "augmented", "done", "pending", "running", "failed", "grasps", "successes", "robust",
             "evaluations"],
            [[tot[k] for k in ("objects", "core", "augmented", "done", "pending", "running", "failed", "grasps",
                               "successes", "robust", "evaluations")]],
            left=0,
        ),
    ]
    if s.summary_rows:
        parts.append(_table(
            ["source", "kind", "status", "objects", "grasps", "successes", "robust", "evaluations"],
            [[r["source"] or "(no source)", r["kind"], r["status"], r["objects"], r["grasps"], r["successes"],
              r["robust"], r["evaluations"]] for r in s.summary_rows],
            left=3,
        ))
    rs = s.run_summary
    if rs:
        this = rs.get("this_run") or {}
        rows = [["last run", f"{rs.get('started_at', '?')} to {rs.get('finished_at', '?')}"],
                ["wall time (s)", rs.get("wall_s", "?")],
                ["config", rs.get("config") or "?"],
                ["executor", json.dumps(rs.get("executor"), sort_keys=True) if rs.get("executor") else "?"]]
        for k in ("objects_searched", "objects_reused", "objects_failed", "objects_per_hour", "robust_grasps",
                  "robust_per_core_hour"):
            if k in this:
                rows.append([k.replace("_", " "), this[k]])
        parts.append("<h3>Last generation run (run_summary.json)</h3>")
        parts.append(_table(["", "value"], rows, left=2))
    protocols = sorted({o.record.protocol for o in s.objects if o.record.protocol})
    methods = sorted({o.record.method for o in s.objects if o.record.method})
    versions = sorted({o.record.code_version for o in s.objects if o.record.code_version})
    parts.append(
        f"<p>Protocols: {esc(', '.join(protocols) or 'not recorded')}. Methods: {esc(', '.join(methods) or 'not recorded')}. "
        f"Code versions: {esc(', '.join(versions) or 'not recorded')}.</p>"
    )
    for e in entries:
        parts.append(f'<h2 id="{esc(e.key)}">{esc(e.title)}</h2>')
        parts.append(f"<figure>{_img(e.path, e.title)}<figcaption>{esc(e.caption)}</figcaption></figure>")
    if archives:
        parts.append('<h2 id="archives">Archive maps</h2>')
        parts.append("<p>Success archive of each object: every dot is the wrist (hand base) position of a "
                     "successful grasp in the object frame, coloured by its quality (the hotter the better; grey: "
                     "not measured), over the object's silhouette. Core objects are followed by some of their "
                     "augmentations, so the transferred archives can be compared.</p>")
        parts.append(f"<p>Drawn for a sample of {len(archives)} of the {tot['done']} finished objects (each "
                     "source's core objects in turn, each with up to 3 augmentations; <code>--max-archives</code> "
                     "sets how many): " + esc(", ".join(a.title for a in archives)) + ". The other figures "
                     "cover every object, from the catalog.</p>")
        parts.append('<div class="grid">')
        for a in archives:
            parts.append(f"<figure>{_img(a.path, a.title)}<figcaption>{esc(a.title)}: {esc(a.caption)}"
                         "</figcaption></figure>")
        parts.append("</div>")
    if views:
        parts.append('<h2 id="views">Camera views</h2>')
        parts.append("<p>What a depth camera sees of some objects (docs/observations.md): per view, the exact depth "
                     "image with the pad centres of a few robust grasps (red crosses, where they project into the "
                     "image), and the partial point cloud seen from the side with those grasps drawn in.</p>")
        for v in views:
            parts.append(f"<figure>{_img(v.path, v.title)}<figcaption>{esc(v.title)}: {esc(v.caption)}</figcaption></figure>")
    if hands:
        parts.append('<h2 id="hands">Hands</h2>')
        parts.append("<p>Objects searched with a multi-finger hand (docs/grippers.md, \"Hands\"): their best grasps, "
                     "each drawn as the hand's collision geometry (one convex hull per link) at the joints where "
                     "they came to rest after closing (<code>grasps/hand/grasp_qpos</code>), in three projections "
                     "of the object frame. A hand whose YAML (recorded in <code>run/gripper_json</code>) is not "
                     "found here is drawn as grasp frames instead, and the figure and the warnings say so.</p>")
        for h in hands:
            parts.append(f"<figure>{_img(h.path, h.title)}<figcaption>{esc(h.title)}: {esc(h.caption)}</figcaption></figure>")
    parts.append('<h2 id="notes">Notes</h2><ul>')
    parts.append(f"<li>Transfer threshold: {threshold} successful grasps on the augmented object. Where a grasp "
                 "file does not mark which successes came from the transferred grasps, all successes of the "
                 "augmented object count (the search stops right after the bootstrap step).</li>")
    n_hist = tot["objects_with_history"]
    if n_hist:
        parts.append(f"<li>Per-generation history found for {n_hist} of {tot['done']} finished objects.</li>")
    else:
        parts.append("<li>Per-generation search history: not recorded. Looked in: "
                     + "; ".join(f"<code>{esc(w)}</code>" for w in s.history_searched) + ".</li>")
    note = (f"Hold estimates recorded for {tot['objects_with_hold_estimates']} of {tot['done']} finished objects"
            if tot["objects_with_hold_estimates"] else "Hold estimates: not recorded")
    if tot["objects_hold_unknown"]:
        note += (f"; the catalog summaries of {tot['objects_hold_unknown']} objects predate hold estimates "
                 "(summary version 1), so theirs are not drawn")
    parts.append(f"<li>{esc(note)}.</li>")
    n_rescaled = sum(o.rescale_factor is not None for o in s.objects)
    parts.append(f"<li>Rescale factors recorded for {n_rescaled} of {tot['objects']} objects.</li>")
    parts.append("</ul>")
    failed = [o for o in s.objects if o.record.status == "failed"]
    if failed:
        parts.append(f"<h3>Failed objects ({len(failed)})</h3>")
        parts.append(_table(["object", "source", "attempts", "error"],
                            [[o.name, o.source, o.record.attempts, (o.record.error or "")[:300]] for o in failed[:100]],
                            left=4))
        if len(failed) > 100:
            parts.append(f"<p>... and {len(failed) - 100} more.</p>")
    if s.warnings:
        parts.append(f"<h3>Warnings ({len(s.warnings)})</h3><ul>")
        parts.extend(f'<li class="warn">{esc(w)}</li>' for w in s.warnings[:200])
        parts.append("</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)


def figure_files(out_dir: str | os.PathLike) -> list[Path]:
    """The PNG files of a report folder."""
    return sorted(Path(out_dir).glob("*.png"))


__all__ = ["build_report", "figure_files", "REPORT_DIR", "HTML_NAME"]

