"""Regenerate the figures of the docs from the code: ``python docs/img/make_figures.py [OUT_DIR]``.

- ``gripper_frame.png``: the Panda hand's convex collision hulls (``qdgset.grippers.panda``) in the
  gripper frame, looking along ``+y`` (the closing plane x-z) and along ``-x`` (the y-z plane),
  with the axes and the documented offsets along ``+z``.
- ``gripper_<name>.png``: each built-in gripper open and shut (``qdgset gripper check``'s drawing).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _outline(points2d: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points2d)
    return points2d[hull.vertices]


def gripper_frame(out: Path, width: float | None = None) -> Path:
    """Draw the hand open by ``width`` (default: fully open, 0.08 m) into ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    from qdgset.grippers import panda

    w = panda.MAX_OPENING if width is None else float(width)
    geo = panda.hand_geometry()
    bodies = {
        "hand": geo.hand,
        "left finger": geo.finger_left + np.array([0.5 * w, 0.0, panda.FINGER_JOINT_Z]),
        "right finger": geo.finger_right + np.array([-0.5 * w, 0.0, panda.FINGER_JOINT_Z]),
    }
    colours = {"hand": "#b8c4d6", "left finger": "#e8c39e", "right finger": "#e8c39e"}
    levels = [
        (0.0, "origin: hand base (flange side)"),
        (panda.FINGER_JOINT_Z, f"finger joints z = {panda.FINGER_JOINT_Z}"),
        (panda.PALM_Z, f"palm z = {panda.PALM_Z}"),
        (panda.TCP_Z, f"pad centre (TCP) z = {panda.TCP_Z}"),
        (panda.FINGERTIP_Z, f"fingertips z = {panda.FINGERTIP_Z}"),
    ]

    fig = Figure(figsize=(12.0, 5.6), dpi=110)
    axes = fig.subplots(1, 2, gridspec_kw={"width_ratios": [0.23, 0.22]})
    views = [(0, "x", "looking along +y: the closing plane (x, z)"), (1, "y", "looking along -x: the (y, z) plane")]
    for ax, (dim, name, title) in zip(axes, views):
        for label, v in bodies.items():
            poly = _outline(v[:, [dim, 2]])
            ax.add_patch(Polygon(poly, closed=True, facecolor=colours[label], edgecolor="#44546a", lw=1.0, alpha=0.9))
        for z, text in levels:
            ax.axhline(z, color="#888888", lw=0.6, ls="--", zorder=0)
            if dim == 1:
                ax.text(0.037, z, text, va="center", ha="left", fontsize=8.5, color="#333333")
        # axes of the gripper frame
        L = 0.035
        ax.annotate("", xy=(L, 0), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="#c0392b", lw=2))
        ax.text(L + 0.003, -0.004, f"+{name}", color="#c0392b", fontsize=11, va="top")
        ax.annotate("", xy=(0, L), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="#2c6fbb", lw=2))
        ax.text(0.003, L + 0.004, "+z (approach)", color="#2c6fbb", fontsize=11)
        ax.plot([0], [0], "ko", ms=4)
        ax.set_xlabel(f"{name} (m)")
        ax.set_ylabel("z (m)")
        ax.set_title(title, fontsize=10)
        ax.set_aspect("equal")
        ax.grid(alpha=0.2)
    # the opening, between the pad faces, at the pad centre
    ax = axes[0]
    ax.annotate("", xy=(0.5 * w, panda.TCP_Z), xytext=(-0.5 * w, panda.TCP_Z),
                arrowprops=dict(arrowstyle="<->", color="#2e7d32", lw=1.5))
    ax.text(0.0, panda.FINGERTIP_Z + 0.004, f"opening 0 to {panda.MAX_OPENING:.2f} m (drawn: {w:.2f})", ha="center",
            fontsize=8.5, color="#2e7d32")
    ax.set_xlim(-0.115, 0.115)
    ax.set_ylim(-0.03, 0.125)
    axes[1].set_xlim(-0.045, 0.175)
    axes[1].set_ylim(-0.03, 0.125)
    fig.suptitle("qdgset / ACRONYM gripper frame of the Franka Panda hand (collision hulls, metres)", fontsize=11)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out_dir = Path(args[0]) if args else HERE
    print(gripper_frame(out_dir / "gripper_frame.png"))
    from qdgset.grippers.load import BUILTIN, load_gripper
    from qdgset.report.gripper_figure import gripper_figure

    for name in BUILTIN:  # docs/grippers.md: each built-in gripper open and shut
        print(gripper_figure(load_gripper(name), out_dir / f"gripper_{name}.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
