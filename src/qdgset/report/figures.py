"""The report's figures (matplotlib, Agg, no global pyplot state).

Every function returns a :class:`matplotlib.figure.Figure` whose panels are titled and whose axes
carry labels with units. Where the dataset does not record what a panel needs, the panel stays
(titled and labelled, so the reader sees what would be there) and says "not recorded" and why.

One job, about 700 lines: one short function per figure of the report (objects, grasps,
archive maps, camera views, hands at their grasps), sharing the colours, figure size and "not recorded" panels defined at the top.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from qdgset.dataset.summary import QUALITY_EDGES
from qdgset.report.data import DatasetSummary, Label, ObjectStats
from qdgset.report.glyph import colormap, transform_points
from qdgset.report.shape import GraspShapes, Shape, outline_2d

CORE_COLOR = "tab:red"
AUG_COLOR = "tab:blue"
DPI = 100


def new_figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), layout="constrained", dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def not_recorded(ax: Axes, message: str) -> None:
    """Mark a panel as empty for lack of data (it keeps its title and axis labels)."""
    ax.text(0.5, 0.5, "not recorded\n\n" + message, ha="center", va="center", transform=ax.transAxes,
            fontsize=9, color="0.3", wrap=True,
            bbox=dict(boxstyle="round", facecolor="0.95", edgecolor="0.7"))
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_gid("not-recorded")


def _int_axis(ax: Axes, axis: str = "y") -> None:
    from matplotlib.ticker import MaxNLocator

    (ax.yaxis if axis == "y" else ax.xaxis).set_major_locator(MaxNLocator(integer=True))


def _group_label(source: str, augmented: bool) -> str:
    return f"{source}-aug" if augmented else source


def _sources(objs: Sequence[ObjectStats]) -> list[str]:
    return sorted({o.source for o in objs})


# --------------------------------------------------------------------------------------------
# Objects
# --------------------------------------------------------------------------------------------
def objects_per_source(s: DatasetSummary) -> Figure:
    fig = new_figure(7, 4)
    ax = fig.subplots()
    ax.set_title("objects per source")
    ax.set_xlabel("source")
    ax.set_ylabel("objects (count)")
    if not s.objects:
        not_recorded(ax, "the catalog holds no objects")
        return fig
    srcs = s.sources()
    x = np.arange(len(srcs))
    core = np.array([sum(1 for o in s.objects if o.source == k and not o.augmented) for k in srcs])
    aug = np.array([sum(1 for o in s.objects if o.source == k and o.augmented) for k in srcs])
    ax.bar(x, core, color=CORE_COLOR, label="core")
    ax.bar(x, aug, bottom=core, color=AUG_COLOR, label="augmented")
    for i, k in enumerate(srcs):
        objs = [o for o in s.objects if o.source == k]
        done = sum(o.done for o in objs)
        failed = sum(o.record.status == "failed" for o in objs)
        note = f"{len(objs)}" + (f"\n{done} done" if done != len(objs) else "") + (f", {failed} failed" if failed else "")
        ax.text(i, core[i] + aug[i], note, ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, srcs, rotation=30 if len(srcs) > 5 else 0, ha="right" if len(srcs) > 5 else "center")
    ax.set_ylim(0, max(1, (core + aug).max()) * 1.25)
    _int_axis(ax)
    ax.legend(loc="upper right", fontsize=8)
    return fig


def core_vs_augmented(s: DatasetSummary) -> Figure:
    srcs = s.sources()
    fig = new_figure(7, 1.6 + 0.45 * (len(srcs) + 1))
    ax = fig.subplots()
    ax.set_title("core vs augmented objects")
    ax.set_xlabel("share of objects (%)")
    ax.set_ylabel("source")
    if not s.objects:
        not_recorded(ax, "the catalog holds no objects")
        return fig
    labels = ["all"] + srcs
    groups = [s.objects] + [[o for o in s.objects if o.source == k] for k in srcs]
    n = np.array([len(g) for g in groups], dtype=float)
    n_aug = np.array([sum(o.augmented for o in g) for g in groups], dtype=float)
    core_pct = 100.0 * (n - n_aug) / np.maximum(n, 1)
    aug_pct = 100.0 - core_pct
    y = np.arange(len(labels))[::-1]
    ax.barh(y, core_pct, color=CORE_COLOR, label="core")
    ax.barh(y, aug_pct, left=core_pct, color=AUG_COLOR, label="augmented")
    for yi, c, a, k in zip(y, core_pct, aug_pct, n):
        ax.text(1, yi, f"{c:.0f}% core", va="center", ha="left", fontsize=8, color="white")
        if a > 0:
            ax.text(99, yi, f"{a:.0f}% aug. (n={int(k)})", va="center", ha="right", fontsize=8, color="white")
    ax.set_yticks(y, labels)
    ax.set_xlim(0, 100)
    fig.legend(handles=ax.containers, labels=["core", "augmented"], loc="outside lower center", ncols=2, fontsize=8)
    return fig


def _log_size_axis(ax: Axes, lo: float, hi: float) -> None:
    """A log axis of sizes in metres with readable labels even over a narrow range (a log axis
    spanning less than a decade would otherwise show a single tick label)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    decades = np.log10(hi / lo)
    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0,) if decades > 2.5 else (1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _p: f"{v:.3g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    if len([t for t in ax.get_xticks() if lo <= t <= hi]) < 3:
        ticks = np.geomspace(lo, hi, 5)[1:-1]
        ax.set_xticks(ticks, [f"{t:.3g}" for t in ticks])


def object_sizes(s: DatasetSummary) -> Figure:
    """Size histograms (bounding-box diagonal): before and after rescaling per source where the
    catalog records rescale factors; one panel of the stored sizes where nothing was rescaled."""
    objs = [o for o in s.objects if o.size_after is not None]
    rescaled = [o for o in objs if o.size_before is not None]
    unit = "bounding-box diagonal (m, log scale)"
    if rescaled:
        fig = new_figure(11, 4)
        ax_b, ax_a = fig.subplots(1, 2, sharex=True)
        panels = ((ax_b, f"object sizes before rescaling ({len(rescaled)} rescaled)"),
                  (ax_a, "object sizes after rescaling (as stored)"))
    else:
        fig = new_figure(7, 4)
        ax_a = fig.subplots()
        ax_b = None
        panels = ((ax_a, "object sizes (as stored; no object of this dataset was rescaled)"),)
    for ax, t in panels:
        ax.set_title(t, fontsize=10)
        ax.set_xlabel(unit)
        ax.set_ylabel("objects (count)")
    if not objs:
        for ax, _t in panels:
            not_recorded(ax, "no object sizes in the catalog")
        return fig
    before_all = np.array([o.size_before if o.size_before is not None else o.size_after for o in objs])
    after_all = np.array([o.size_after for o in objs])
    lo = float(min(before_all.min(), after_all.min())) * 0.85
    hi = float(max(before_all.max(), after_all.max())) * 1.15
    edges = np.geomspace(lo, hi, 26)
    groups = sorted({_group_label(o.source, o.augmented) for o in objs})
    colors = _palette(len(groups))
    sel = [[i for i, o in enumerate(objs) if _group_label(o.source, o.augmented) == g] for g in groups]
    labels = [f"{g} (n={len(ix)})" for g, ix in zip(groups, sel)]
    ax_a.hist([after_all[ix] for ix in sel], bins=edges, stacked=True, color=colors, label=labels)
    if ax_b is not None:
        ax_b.hist([before_all[ix] for ix in sel], bins=edges, stacked=True, color=colors, label=labels)
    for ax, _t in panels:
        _int_axis(ax)
        _log_size_axis(ax, lo, hi)
        ax.legend(fontsize=7, loc="upper right")
    return fig


def _palette(n: int) -> list:
    import matplotlib

    cm = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return [cm(i % cm.N) for i in range(n)]


# --------------------------------------------------------------------------------------------
# Grasps
# --------------------------------------------------------------------------------------------
def _box_groups(objs: Sequence[ObjectStats], value) -> tuple[list[str], list[np.ndarray], list[str]]:
    labels, data, colors = [], [], []
    for src in _sources(objs):
        for aug in (False, True):
            vals = [value(o) for o in objs if o.source == src and o.augmented == aug]
            vals = [v for v in vals if v is not None]
            if vals:
                labels.append(_group_label(src, aug))
                data.append(np.asarray(vals, dtype=float))
                colors.append(AUG_COLOR if aug else CORE_COLOR)
    return labels, data, colors


def _boxplot(ax: Axes, labels, data, colors) -> None:
    ticks = [f"{lab}\n(n={d.size})" for lab, d in zip(labels, data)]
    bp = ax.boxplot(data, tick_labels=ticks, patch_artist=True, showfliers=False, widths=0.6)
    for patch, c in zip(bp["boxes"], colors):
        patch.set_facecolor(c)
        patch.set_alpha(0.45)
    for med in bp["medians"]:
        med.set_color("black")
    for i, d in enumerate(data):
        jitter = np.random.default_rng(i).uniform(-0.15, 0.15, d.size)
        ax.scatter(np.full(d.size, i + 1) + jitter, d, s=6, color=colors[i], alpha=0.6, zorder=3)
    allv = np.concatenate(data)
    pos = allv[allv > 0]
    if pos.size and pos.max() / max(pos.min(), 1) > 50:
        ax.set_yscale("symlog", linthresh=1)
    if len(labels) > 5:
        ax.tick_params(axis="x", labelrotation=30)


def grasps_per_object(s: DatasetSummary) -> Figure:
    fig = new_figure(11, 4.2)
    axes = fig.subplots(1, 3)
    objs = s.done()
    specs = (
        ("successful grasps per object", "successful grasps (count)", lambda o: o.record.successes),
        ("robust grasps per object", "robust grasps (count)", lambda o: o.record.robust),
        ("stored grasps per object (incl. negatives)", "grasps in the file (count)", lambda o: o.record.grasps),
    )
    for ax, (title, ylabel, fn) in zip(axes, specs):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("source (-aug: augmented objects)")
        ax.set_ylabel(ylabel)
        labels, data, colors = _box_groups(objs, fn)
        if not data:
            not_recorded(ax, "no finished objects")
            continue
        _boxplot(ax, labels, data, colors)
    return fig


class LabelText(NamedTuple):
    """How :func:`label_core_vs_augmented` names a label of the successes."""

    panel: str  # panel title, before the source
    title: str  # title of the figure's single panel where nothing is recorded
    axis: str  # x axis label
    empty: str  # what that panel says
    bars: bool  # levels drawn as bars where few (else always binned)


#: Qualities of k re-trials lie on 0, 1/k, ..., 1; hold estimates (posterior means under each
#: object's prior) on no common grid, so they are always binned.
LABEL_TEXT: dict[str, LabelText] = {
    "quality": LabelText("grasp quality", "grasp quality, core vs augmented", "grasp quality (DR success fraction, 0-1)",
                         "no measured qualities (quality is NaN\nwhere domain randomisation did not run)", True),
    "hold": LabelText("hold estimate", "hold estimates, core vs augmented",
                      "hold estimate (posterior mean of the\nhold probability, 0-1)",
                      "no hold estimates (grasp files written before\nqdg-shake@4 carry none; NaN where no re-trial ran)",
                      False),
}


def _quality_group(objs: Sequence[ObjectStats], levels: np.ndarray | None,
                   label: Label = "quality") -> tuple[int, float, np.ndarray]:
    """(measured values of ``label``, their sum, counts per level, or per QUALITY_EDGES bin when
    ``levels`` is None) of a group of objects, from their per-object level counts or histograms."""
    n = sum(o.label_n(label) for o in objs)
    total = sum(o.levels(label)[3] for o in objs)
    if levels is not None:
        counts = np.zeros(levels.size)
        for o in objs:
            lvs, cs, _h, _s = o.levels(label)
            for lv, c in zip(lvs, cs):
                counts += c * (np.abs(lv - levels) < 1e-6)
        return n, total, counts
    counts = np.zeros(len(QUALITY_EDGES) - 1)
    for o in objs:
        lvs, cs, hist, _s = o.levels(label)
        if hist is not None:
            counts += hist
        elif lvs.size:
            counts += np.histogram(lvs, bins=QUALITY_EDGES, weights=cs)[0]
    return n, total, counts


def quality_core_vs_augmented(s: DatasetSummary, max_panels: int = 6) -> Figure:
    """Quality distributions of the successes, core against augmented objects, per source (from
    the per-object level counts the catalog stores, not the grasp files)."""
    return label_core_vs_augmented(s, "quality", max_panels)


def hold_core_vs_augmented(s: DatasetSummary, max_panels: int = 6) -> Figure:
    """Hold estimate distributions of the successes, core against augmented objects, per source;
    "not recorded" where no object has hold estimates (files written before ``qdg-shake@4``)."""
    return label_core_vs_augmented(s, "hold", max_panels)


def label_core_vs_augmented(s: DatasetSummary, label: Label = "quality", max_panels: int = 6) -> Figure:
    """Distributions of a [0, 1] label of the successes (``quality`` or ``hold``), core against
    augmented objects, per source, from the per-object level counts the catalog stores."""
    what, empty_title, xlabel, empty, bars = LABEL_TEXT[label]
    objs = [o for o in s.done() if o.label_n(label)]
    srcs = _sources(objs)
    if len(srcs) > max_panels:
        # the sources with most measured grasps get a panel each; the rest share one
        counts = {k: sum(o.label_n(label) for o in objs if o.source == k) for k in srcs}
        keep = sorted(srcs, key=lambda k: -counts[k])[: max_panels - 1]
        panels = [(k, [k]) for k in sorted(keep)] + [("other sources", [k for k in srcs if k not in keep])]
    else:
        panels = [(k, [k]) for k in srcs]
    n = max(1, len(panels))
    fig = new_figure(min(4.2 * n, 16), 3.8)
    axes = np.atleast_1d(fig.subplots(1, n, squeeze=False)[0])
    edges = QUALITY_EDGES
    if not panels:
        ax = axes[0]
        ax.set_title(empty_title)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("share of successful grasps (fraction per bin)")
        unknown = sum(o.hold_unknown for o in s.done()) if label == "hold" else 0
        if unknown:
            empty += f"\n({unknown} objects' catalog summaries predate hold estimates)"
        not_recorded(ax, empty)
        return fig
    # k DR re-trials give qualities on the levels 0, 1/k, ..., 1: bars on those levels read better
    hist_only = not bars or any(o.levels(label)[2] is not None for o in objs)
    levels = None if hist_only else np.unique(np.round(np.concatenate([o.levels(label)[0] for o in objs]), 6))
    discrete = levels is not None and levels.size <= 12
    for ax, (title, members) in zip(axes, panels):
        ax.set_title(f"{what}: {title}", fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("share of successful grasps (fraction per bin)" if not discrete else
                      "share of successful grasps (fraction per level)")
        groups = [(aug, color, name, _quality_group(sel, levels if discrete else None, label))
                  for aug, color, name in ((False, CORE_COLOR, "core"), (True, AUG_COLOR, "augmented"))
                  if (sel := [o for o in objs if o.source in members and o.augmented == aug])]
        width = 0.8 * (float(np.diff(levels).min()) if discrete and levels.size > 1 else 0.2) / max(1, len(groups))
        for k, (aug, color, name, (qn, qsum, counts)) in enumerate(groups):
            text = f"{name} ({qn} grasps, mean {qsum / qn:.2f})"
            if discrete:
                off = (k - (len(groups) - 1) / 2) * width
                ax.bar(levels + off, counts / qn, width=width, color=color, alpha=0.75, label=text)
            else:
                ax.hist(edges[:-1], bins=edges, weights=counts / qn, histtype="step", linewidth=1.8, color=color,
                        label=text)
        ax.set_xlim(-0.1 if discrete else 0, 1.1 if discrete else 1)
        if discrete and levels.size <= 6:
            ax.set_xticks(levels, [f"{lv:.2f}" for lv in levels])
        ax.legend(fontsize=7, loc="best")
    return fig


def transfer_success(s: DatasetSummary, threshold: int = 500) -> Figure:
    """Transfer from core to augmented objects: successful when ≥ ``threshold`` grasps carry over."""
    fig = new_figure(11, 4)
    ax_c, ax_a = fig.subplots(1, 2)
    ax_c.set_title("successful transfers per core object", fontsize=10)
    ax_c.set_xlabel(f"augmented objects with >= {threshold} successful grasps (% of its augmentations)")
    ax_c.set_ylabel("core objects (count)")
    ax_a.set_xlabel("successful transferred grasps per augmented object (count)")
    ax_a.set_ylabel("augmented objects (count)")
    aug = [o for o in s.done() if o.augmented]
    if not aug:
        ax_a.set_title("transferred grasps per augmented object", fontsize=10)
        msg = "no finished augmented objects in this dataset"
        not_recorded(ax_c, msg)
        not_recorded(ax_a, msg)
        return fig
    vals = np.array([o.transfer_successes if o.transfer_successes is not None else (o.record.successes or 0)
                     for o in aug], dtype=float)
    ok = vals >= threshold
    ax_a.set_title(f"transfer success rate {100 * ok.mean():.0f}% ({int(ok.sum())}/{ok.size} augmented objects)",
                   fontsize=10)
    hi = max(float(vals.max()), threshold) * 1.05
    ax_a.hist(vals, bins=np.linspace(0, hi, 26), color=AUG_COLOR, alpha=0.7)
    ax_a.axvline(threshold, color="black", linestyle="--", linewidth=1.2, label=f"threshold {threshold}")
    ax_a.legend(fontsize=8)
    _int_axis(ax_a)
    _int_axis(ax_c)
    by_core: dict[str, list[bool]] = {}
    for o, good in zip(aug, ok):
        by_core.setdefault(o.record.core_object, []).append(bool(good))
    rates = np.array([100.0 * np.mean(v) for v in by_core.values()])
    full = sum(all(v) for v in by_core.values())
    ax_c.hist(rates, bins=np.linspace(0, 100, 11), color=CORE_COLOR, alpha=0.7)
    ax_c.set_xlim(0, 100)
    ax_c.set_title(f"successful transfers per core object ({full}/{len(by_core)} with all transfers successful)",
                   fontsize=10)
    return fig


#: Points of the median curve at most (the union of every curve's x values up to this many).
MAX_GRID = 2000
#: Per-object thin lines drawn at most in the sample-efficiency figure (an even sample beyond).
MAX_THIN_LINES = 400


def median_curve(xs: Sequence[np.ndarray], ys: Sequence[np.ndarray], n: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """The pointwise median of step-wise curves ``(xs[i], ys[i])``, each held at its last value
    after it ends (a finished search keeps what it found), over the range where any curve has
    points. A curve with a single point (a bootstrapped object stopped after its first
    generation) contributes that point from its x on; where no curve has started, no value."""
    xs = [np.asarray(x, float).reshape(-1) for x in xs]
    ys = [np.asarray(y, float).reshape(-1) for y in ys]
    pairs = [(x, y) for x, y in zip(xs, ys) if x.size and x.size == y.size and np.isfinite(x).all()]
    if not pairs:
        return np.zeros(0), np.zeros(0)
    lo = min(float(x.min()) for x, _ in pairs)
    hi = max(float(x.max()) for x, _ in pairs)
    grid = np.unique(np.concatenate([np.linspace(lo, hi, n)] + [x for x, _ in pairs])) if hi > lo else np.array([lo])
    if grid.size > MAX_GRID:  # thousands of objects: the union of their x values would make the
        grid = np.unique(np.concatenate([np.linspace(lo, hi, MAX_GRID), [hi]]))  # curves matrix huge
    curves = np.full((len(pairs), grid.size), np.nan)
    for i, (x, y) in enumerate(pairs):
        order = np.argsort(x, kind="stable")
        x, y = x[order], y[order]
        started = grid >= x[0]
        idx = np.searchsorted(x, grid[started], side="right") - 1
        curves[i, started] = y[np.clip(idx, 0, len(x) - 1)]
    ok = np.isfinite(curves).any(axis=0)
    with np.errstate(all="ignore"):
        med = np.array([np.median(c[np.isfinite(c)]) for c in curves[:, ok].T]) if ok.any() else np.zeros(0)
    return grid[ok], med


def sample_efficiency(s: DatasetSummary) -> Figure:
    fig = new_figure(11, 4.2)
    ax_h, ax_r = fig.subplots(1, 2)
    ax_h.set_title("robust grasps during the search", fontsize=10)
    ax_h.set_xlabel("evaluations (simulated trials)")
    ax_h.set_ylabel("robust grasps in the archive (count)")
    ax_r.set_title("evaluations per robust grasp", fontsize=10)
    ax_r.set_xlabel("object kind (core: from scratch, augmented: bootstrapped)")
    ax_r.set_ylabel("evaluations per robust grasp (trials/grasp)")
    done = s.done()
    hist = [o for o in done if o.history is not None and len(o.history)]
    if hist:
        what = "robust"
        if all(o.history.robust is None for o in hist):
            what = "successes"
            ax_h.set_ylabel("successful grasps in the archive (count)")
            ax_h.set_title("successful grasps during the search (robust not logged)", fontsize=10)
        for aug, color, label in ((False, CORE_COLOR, "core (from scratch)"), (True, AUG_COLOR, "augmented (bootstrapped)")):
            group = [o for o in hist if o.augmented == aug and getattr(o.history, what) is not None]
            if not group:
                continue
            step = max(1, -(-len(group) // MAX_THIN_LINES))  # every object's line up to MAX_THIN_LINES
            for o in group[::step]:
                ax_h.plot(o.history.evaluations, getattr(o.history, what), color=color, alpha=0.25, linewidth=0.8)
            grid, med = median_curve([o.history.evaluations for o in group], [getattr(o.history, what) for o in group])
            if len(grid):
                ax_h.plot(grid, med, color=color, linewidth=2.2, label=f"{label}: median of {len(group)}",
                          marker="o" if len(grid) < 3 else None)
        ax_h.legend(fontsize=8, loc="upper left")
    else:
        not_recorded(ax_h, "no per-generation history in the grasp files or run logs\n"
                           "(see the report's notes for the places searched)")
    labels, data, colors, totals = [], [], [], []
    for aug, color, label in ((False, CORE_COLOR, "core"), (True, AUG_COLOR, "augmented")):
        grp = [o for o in done if o.augmented == aug and o.record.evaluations and o.record.robust]
        if not grp:
            continue
        ev = np.array([o.record.evaluations for o in grp], dtype=float)
        rb = np.array([o.record.robust for o in grp], dtype=float)
        evf = np.array([o.record.evaluations_valid_first or np.nan for o in grp], dtype=float)
        labels.append(label)
        data.append(ev / rb)
        colors.append(color)
        tot = f"{label}: {ev.sum() / rb.sum():.1f} trials/robust"
        if np.isfinite(evf).all():
            tot += f" ({evf.sum() / rb.sum():.1f} valid-first)"
        totals.append(tot)
    if data:
        _boxplot(ax_r, labels, data, colors)
        ax_r.text(0.98, 0.97, "all objects together:\n" + "\n".join(totals), transform=ax_r.transAxes,
                  ha="right", va="top", fontsize=8, bbox=dict(boxstyle="round", facecolor="white", alpha=0.8))
    else:
        not_recorded(ax_r, "no finished object with evaluations and robust grasps")
    return fig


# --------------------------------------------------------------------------------------------
# Archive maps
# --------------------------------------------------------------------------------------------
_PLANES = ((0, 1, "top view (x-y)"), (0, 2, "front view (x-z)"), (1, 2, "side view (y-z)"))


def _silhouette(ax: Axes, vertices: np.ndarray, faces: np.ndarray, i: int, j: int) -> None:
    from matplotlib.collections import PolyCollection

    tri = vertices[faces][:, :, [i, j]]
    ax.add_collection(PolyCollection(tri, facecolors="0.82", edgecolors="none", zorder=1))
    # one pass of edges along the convex outline, to give the silhouette a contour
    try:
        from scipy.spatial import ConvexHull

        pts = vertices[:, [i, j]]
        hull = ConvexHull(pts)
        loop = np.append(hull.vertices, hull.vertices[0])
        ax.plot(pts[loop, 0], pts[loop, 1], color="0.55", linewidth=0.8, zorder=1)
    except Exception:  # noqa: BLE001 - degenerate (flat) meshes have no 2-D hull
        pass


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """A lighter mesh for drawing (quadric decimation; the largest faces when that is unavailable)."""
    if len(faces) <= max_faces:
        return vertices, faces
    try:
        import fast_simplification

        v, f = fast_simplification.simplify(np.asarray(vertices, np.float32), np.asarray(faces, np.int64),
                                            target_reduction=1.0 - max_faces / len(faces))
        if len(f):
            return np.asarray(v, float), np.asarray(f, np.int64)
    except Exception:  # noqa: BLE001 - optional speed-up
        pass
    tri = vertices[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = np.argsort(-area)[:max_faces]
    return vertices, faces[keep]


def archive_map(name: str, descriptors: np.ndarray, quality: np.ndarray, vertices: np.ndarray | None,
                faces: np.ndarray | None, *, subtitle: str = "") -> Figure:
    """The success archive of one object: each wrist position a dot coloured by quality, in three
    orthogonal projections over the object's silhouette (as the paper's archive figures)."""
    from matplotlib.colors import Normalize

    # a fixed layout: constrained layout would double the drawing time of these many small maps
    fig = Figure(figsize=(13, 4.3), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = [fig.add_axes((0.055 + k * 0.295, 0.13, 0.23, 0.7)) for k in range(3)]
    d = np.asarray(descriptors, float).reshape(-1, 3)
    q = np.asarray(quality, float).reshape(-1)
    measured = np.isfinite(q)
    fig.suptitle(f"success archive of {name}: {len(d)} grasps (wrist positions, colour = quality)"
                 + (f" — {subtitle}" if subtitle else ""), fontsize=11)
    cmap = colormap()
    norm = Normalize(0.0, 1.0)
    order = np.argsort(np.where(measured, q, -1.0), kind="stable")  # best on top
    pts = [d]
    if vertices is not None and faces is not None:
        vertices, faces = decimate(vertices, faces)
        pts.append(vertices)
    allp = np.concatenate(pts)
    centre = 0.5 * (allp.min(0) + allp.max(0))
    half = 0.5 * float((allp.max(0) - allp.min(0)).max()) * 1.08 + 1e-3
    for ax, (i, j, title) in zip(axes, _PLANES):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(f"{'xyz'[i]} (m, object frame)")
        ax.set_ylabel(f"{'xyz'[j]} (m, object frame)")
        if vertices is not None and faces is not None:
            _silhouette(ax, vertices, faces, i, j)
        if len(d):
            o = order
            nm = o[~measured[o]]
            ax.scatter(d[nm, i], d[nm, j], s=7, color="0.55", alpha=0.8, linewidths=0, zorder=2,
                       label="quality not measured" if nm.size else None)
            m = o[measured[o]]
            ax.scatter(d[m, i], d[m, j], s=7, c=q[m], cmap=cmap, norm=norm, linewidths=0, zorder=3)
            if nm.size:
                ax.legend(fontsize=7, loc="lower right")
        else:
            ax.text(0.5, 0.9, "no successful grasps", transform=ax.transAxes, ha="center", fontsize=9)
        ax.set_xlim(centre[i] - half, centre[i] + half)
        ax.set_ylim(centre[j] - half, centre[j] + half)
        ax.set_aspect("equal")
    from matplotlib.cm import ScalarMappable

    cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=fig.add_axes((0.93, 0.13, 0.012, 0.7), label="<colorbar>"))
    cb.set_label("grasp quality (DR success fraction, 0-1)")
    return fig


def grasps_on_object(name: str, vertices: np.ndarray | None, faces: np.ndarray | None, shapes: Sequence[Shape],
                     transforms: np.ndarray, labels: Sequence[str], *, subtitle: str = "",
                     note: str | None = None) -> Figure:
    """A few grasps of one object, one row each, in three orthogonal projections of the object frame
    over the object's silhouette: each grasp's :class:`~qdgset.report.shape.Shape` (a hand's link
    hulls at its grasp, a gripper's hulls) placed by its ``T_object_G`` as filled outlines, a colour
    per finger (the palm grey), or its line drawing where it has no hulls (a hand not found here;
    ``note`` says so)."""
    k = len(shapes)
    lines = [f"{name}: grasps drawn at their grasp configuration (object frame; + the grasp frame's origin)"
             + (f" — {subtitle}" if subtitle else "")] + (textwrap.wrap(note, 160) if note else [])
    head = 0.6 + 0.22 * len(lines)  # inches above the first row
    foot = 0.85  # inches below the last row: its axis labels, then the legend of parts
    h = head + foot + 3.7 * max(k, 1)
    fig = Figure(figsize=(13, h), dpi=DPI)  # a fixed layout: constrained layout doubles the drawing time
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(k, 1), 3, squeeze=False, gridspec_kw=dict(left=0.07, right=0.98, bottom=foot / h,
                                                                       top=1 - head / h, wspace=0.35, hspace=0.4))
    fig.suptitle("\n".join(lines), fontsize=10)
    if vertices is not None and faces is not None:
        vertices, faces = decimate(vertices, faces)
    cycle = _palette(10)
    part_color: dict[str, object] = {}
    for r, (shape, T, label) in enumerate(zip(shapes, transforms, labels)):
        parts = [(transform_points(T[None], p.vertices)[0], p.body, p.name) for p in shape.parts]
        segs = transform_points(T[None], shape.segments)[0]
        allp = np.concatenate([v for v, _b, _n in parts] + [segs.reshape(-1, 3)]
                              + ([vertices] if vertices is not None else []))
        centre = 0.5 * (allp.min(0) + allp.max(0))
        half = 0.5 * float((allp.max(0) - allp.min(0)).max()) * 1.05 + 1e-3
        for ax, (i, j, title) in zip(axes[r], _PLANES):
            ax.set_title(f"{label}: {title}" if i == 0 and j == 1 else title, fontsize=9)
            ax.set_xlabel(f"{'xyz'[i]} (m, object frame)", fontsize=8)
            ax.set_ylabel(f"{'xyz'[j]} (m, object frame)", fontsize=8)
            ax.tick_params(labelsize=7)
            if vertices is not None and faces is not None:
                _silhouette(ax, vertices, faces, i, j)
            for v, body, part in parts:
                o = outline_2d(v[:, [i, j]])
                if o is None:
                    continue
                first = part not in part_color
                if first:  # the palm grey, each finger the next colour
                    part_color[part] = "0.6" if body else cycle[sum(c != "0.6" for c in part_color.values()) % 10]
                c = part_color[part]
                ax.fill(o[:, 0], o[:, 1], facecolor=c, alpha=0.45, edgecolor="0.15", linewidth=0.5, zorder=3,
                        gid="grasp-part", label=part if first else None)
            if not parts:
                ax.add_collection(LineCollection(segs[:, :, [i, j]], colors="tab:red", linewidths=1.8, zorder=3,
                                                 gid="grasp-segment"))
            ax.plot(T[i, 3], T[j, 3], "k+", ms=8, zorder=4)
            ax.set_xlim(centre[i] - half, centre[i] + half)
            ax.set_ylim(centre[j] - half, centre[j] + half)
            ax.set_aspect("equal")
    if part_color:
        fig.legend(loc="lower center", bbox_to_anchor=(0.5, 0.02 / h), fontsize=8, ncols=min(len(part_color), 8))
    return fig


def save(fig: Figure, path) -> None:
    fig.savefig(path, dpi=DPI, format="png")
    fig.clear()


def camera_views(name: str, samples: list[dict], robust_rows: np.ndarray, *, shapes: GraspShapes,
                 max_grasps: int = 6, subtitle: str = "") -> Figure:
    """A few camera views of one object: per view, its depth image with the centres of a handful
    of robust grasps projected in, and its partial point cloud seen from the side (camera x-z plane)
    with those grasps' line drawings (:meth:`qdgset.report.shape.GraspShapes.placed_segments`: a
    parallel-jaw glyph, or a hand at its grasp) drawn in."""
    n = len(samples)
    fig = Figure(figsize=(4.2 * n, 6.4), dpi=DPI)
    FigureCanvasAgg(fig)
    fig.suptitle(f"camera views of {name}" + (f" — {subtitle}" if subtitle else ""), fontsize=11)
    tcp = shapes.tcp_z
    for k, s in enumerate(samples):
        ax_d = fig.add_axes((0.03 + k / n, 0.52, 0.9 / n, 0.38))
        ax_p = fig.add_axes((0.06 + k / n, 0.07, 0.84 / n, 0.36))
        depth = np.where(s["depth"] > 0, s["depth"], np.nan)
        ax_d.imshow(depth, cmap="viridis")
        ax_d.set_title(f"view {s['view']}: depth (m), {len(s['points_camera']):,} points", fontsize=9)
        ax_d.set_xticks([])
        ax_d.set_yticks([])
        G = s["grasps_camera"][robust_rows]
        pad = G[:, :3, 3] + G[:, :3, 2] * tcp
        uv = (s["K"] @ (pad / pad[:, 2:3]).T).T[:, :2] if len(pad) else np.zeros((0, 2))
        h, w = s["depth"].shape
        seen = np.flatnonzero((pad[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h))
        seen = seen[:max_grasps]
        ax_d.scatter(uv[seen, 0], uv[seen, 1], s=16, color="red", marker="x", linewidths=1.2)
        p = s["points_camera"]
        step = max(1, len(p) // 4000)
        ax_p.scatter(p[::step, 0], p[::step, 2], s=1, color="0.35", linewidths=0)
        seg, per = shapes.placed_segments(robust_rows[seen], G[seen])
        dense = len(per) and per.max() > 16  # a hand's link outlines: thin and light, so the points show
        ax_p.add_collection(LineCollection(seg[:, :, [0, 2]], colors="red", linewidths=0.4 if dense else 1.0,
                                           alpha=0.5 if dense else None), autolim=True)
        ax_p.set_xlabel("x (m, camera frame)", fontsize=8)
        ax_p.set_ylabel("z = depth (m)", fontsize=8)
        ax_p.set_title(f"point cloud from the side, {len(seen)} robust grasps", fontsize=9)
        ax_p.invert_yaxis()
        ax_p.set_aspect("equal", adjustable="datalim")
        ax_p.tick_params(labelsize=7)
    return fig
