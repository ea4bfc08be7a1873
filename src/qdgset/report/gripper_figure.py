"""A picture of a gripper spec, open and closed, for ``qdgset gripper check`` and docs/grippers.md.

Two views of the convex hulls the engines collide with: the closing plane (gripper ``x``–``z``)
and the finger width (``y``–``z``), each with the fingers fully open and shut, the palm top, the
pads and the pad centre (the grasp frame's TCP) marked. Metres in the grasp frame ``G``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _outline(points: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    h = ConvexHull(points)
    v = points[h.vertices]
    return np.vstack([v, v[:1]])


def gripper_figure(spec, path: str | Path) -> Path:
    """Write a PNG of ``spec`` (a :class:`~qdgset.grippers.spec.GripperSpec`) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = spec.geometry
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.6), gridspec_kw={"width_ratios": [1, 1, 0.7]})
    for ax, q, title in ((axes[0], spec.max_finger, "open"), (axes[1], 0.0, "closed")):
        left, right = spec.fingers_at(q)
        parts = [(g.hand, "0.6"), (left, "tab:blue"), (right, "tab:orange")] + [(k, "0.4") for k in spec.knuckles_at(q)]
        for part, colour in parts:
            o = _outline(part[:, [0, 2]])
            ax.fill(o[:, 0], o[:, 1], color=colour, alpha=0.5, lw=1, ec="k")
        w = spec.opening_at(q)
        ax.axhline(spec.palm_z, color="k", ls=":", lw=0.8)
        ax.plot([-w / 2, -w / 2], [spec.pad_z_min, spec.pad_z_max], color="tab:red", lw=3)
        ax.plot([w / 2, w / 2], [spec.pad_z_min, spec.pad_z_max], color="tab:red", lw=3)
        ax.plot(0, spec.tcp_z, "r+", ms=12, mew=2)
        ax.annotate("", xy=(0.03, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:red"})
        ax.annotate("", xy=(0, 0.03), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:blue"})
        ax.text(0.032, 0, "x (closing)", fontsize=8, va="center")
        ax.text(0.002, 0.033, "z (approach)", fontsize=8)
        ax.set_title(f"{title}: opening {w * 1000:.1f} mm")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    ax = axes[2]
    for part, colour in ((g.hand, "0.6"), (spec.fingers_at(0.0)[0], "tab:blue")):
        o = _outline(part[:, [1, 2]])
        ax.fill(o[:, 0], o[:, 1], color=colour, alpha=0.5, lw=1, ec="k")
    ax.plot(0, spec.tcp_z, "r+", ms=12, mew=2)
    ax.set_aspect("equal")
    ax.set_title("side (finger width)")
    ax.set_xlabel("y (m)")
    fig.suptitle(f"{spec.name}: pad centre (+) z = {spec.tcp_z * 1000:.1f} mm, palm (dotted) z = {spec.palm_z * 1000:.1f} mm, "
                 f"pads (red) z {spec.pad_z_min * 1000:.1f}–{spec.pad_z_max * 1000:.1f} mm", fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
