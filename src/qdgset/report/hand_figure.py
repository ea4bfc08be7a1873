"""A picture of a hand, open and closed for each synergy, for ``qdgset gripper check`` (docs/grippers.md, "Hands").

One row per synergy; columns: the pre-shape and the synergy's closed targets, each seen along the
grasp frame's ``y`` (``x`` across, ``z`` = approach up) and along ``x`` (``y`` across). Each finger's
collision geometry is drawn as the outline of its points' convex hull, link by link merged per
finger; the grasp frame's origin is marked. Metres in ``G``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qdgset.report.shape import outline_2d


def hand_figure(hand, path: str | Path) -> Path:
    """Write a PNG of ``hand`` (a :class:`~qdgset.grippers.hand.HandSpec`) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = len(hand.synergies)
    fig, axes = plt.subplots(rows, 4, figsize=(14, 3.4 * rows), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    names = ["palm"] + [f.name for f in hand.fingers]
    for r, s in enumerate(hand.synergies):
        for c, (q, state) in enumerate(((hand.preshape, "open"), (hand.targets(s.name), "closed"))):
            pts = hand.geom_points(q)
            for k, (ax, (i, j), lab) in enumerate(zip(axes[r, 2 * c: 2 * c + 2], ((0, 2), (1, 2)), ("x", "y"))):
                for n, name in enumerate(names):
                    if name not in pts:
                        continue
                    o = outline_2d(pts[name][:, [i, j]])
                    if o is not None:
                        active = name == "palm" or name in s.fingers
                        ax.fill(o[:, 0], o[:, 1], color="0.6" if name == "palm" else colours[n % len(colours)],
                                alpha=0.5 if active else 0.15, lw=0.8, ec="k", label=name if (r == 0 and c == 0 and k == 0) else None)
                ax.plot([0], [0], "k+", ms=10)
                ax.set_aspect("equal")
                ax.set_xlabel(f"{lab} (m)")
                ax.set_ylabel("z, approach (m)")
                ax.set_title(f"{s.name}: {state}, seen along {'y' if lab == 'x' else 'x'}", fontsize=9)
    fig.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{hand.name}: span {hand.span * 1000:.0f} mm, reach {hand.reach * 1000:.0f} mm (grasp frame G)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
