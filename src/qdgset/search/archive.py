"""The QDG-6DoF archive (docs/method.md): a 1 cm voxel grid of wrist positions, one elite per voxel.

The grid is a cube centred on the object's bounding-box centre whose side is the object's largest
extent plus the hand's reach on both sides (``2 × fingertip_z``, 0.2244 m for the Panda) plus a margin, rounded
up to whole cells. A wrist outside the cube has no cell: it is rejected, never clamped into a
border cell (the reference code's off-by-one clamp trap).

Insertion of a newcomer into its cell (in batch order, so a batch gives the same archive as
inserting its rows one by one):

- empty cell → inserted;
- success vs. non-success incumbent → replaces it; non-success vs. success incumbent → rejected;
- success vs. success → the larger ``(fitness, robust, quality)`` wins (unmeasured quality counts
  as -1); on a tie the incumbent stays. With ``rank="estimate"`` (the default search under a
  sequential robust label) the hold estimate (the posterior mean, qdgset.sim.label) stands in for
  the raw fraction held: a grasp that held 1 re-trial of 1 does not outrank one that held 9 of 10
  (comparing elites by one lucky run is the winner's curse, Flageat & Cully 2024);
- non-success vs. non-success → the newcomer wins with probability 0.5 (one uniform draw per
  newcomer from the caller's Generator, drawn for every row so results do not depend on which
  branch ran).

Invalid poses (hand penetrating the object) are not inserted: they are not solutions. The
**success archive** is the set of elites with ``success``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdgset.errors import ConfigError
from qdgset.objects.prepare import PreparedObject

#: Status codes returned by :meth:`GridArchive.add`.
REJECTED, OUTSIDE, NEW, REPLACED = 0, -1, 1, 2


@dataclass
class ArchiveStats:
    """Counts over the grid: filled cells, cells whose elite succeeds / is robust, QD score.

    ``qd_score`` = Σ over successful cells of ``1 + fitness`` (each successful voxel is worth 1 to
    3), so that it grows with both coverage and shake resistance.
    """

    cells: int
    filled: int
    successful: int
    robust: int
    qd_score: float
    mean_quality: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class AddResult:
    """Per row of an insertion batch: its cell (-1 outside), status, and whether it made its cell
    newly successful / newly robust."""

    cells: np.ndarray
    status: np.ndarray
    new_success: np.ndarray
    new_robust: np.ndarray

    @property
    def inserted(self) -> np.ndarray:
        return self.status > 0


class GridArchive:
    """Dense voxel grid of elites (structure of arrays); ``cell_size`` in metres.

    Per cell: ``occupied``, ``valid``, ``success``, ``fitness``, ``robust``, ``quality`` (NaN =
    unmeasured), ``genome`` (NaN row when the elite came without one), ``pose`` (4x4) and
    ``sample`` (the caller's index of the elite, e.g. its row in the search log).
    """

    def __init__(self, center: np.ndarray, side: float, genome_dim: int, *, cell_size: float = 0.01,
                 rank: str = "quality") -> None:
        if rank not in ("quality", "estimate"):
            raise ConfigError(f"archive rank must be 'quality' or 'estimate', got {rank!r}")
        self.rank = rank
        if not (cell_size > 0 and side > 0):
            raise ConfigError(f"archive needs a positive side and cell size, got side={side}, cell={cell_size}")
        self.cell_size = float(cell_size)
        self.dims = int(np.ceil(side / cell_size - 1e-9))
        self.side = self.dims * self.cell_size
        self.center = np.asarray(center, dtype=float).reshape(3)
        self.lower = self.center - 0.5 * self.side
        self.genome_dim = int(genome_dim)
        n = self.dims**3
        self.occupied = np.zeros(n, bool)
        self.valid = np.zeros(n, bool)
        self.success = np.zeros(n, bool)
        self.fitness = np.zeros(n, np.int8)
        self.robust = np.zeros(n, bool)
        self.quality = np.full(n, np.nan)
        self.estimate = np.full(n, np.nan)
        self.genome = np.full((n, self.genome_dim), np.nan)
        self.pose = np.zeros((n, 4, 4))
        self.sample = np.full(n, -1, np.int64)

    @classmethod
    def for_object(cls, obj: PreparedObject, genome_dim: int, *, cell_size: float = 0.01, margin: float = 0.02,
                   reach: float, rank: str = "quality") -> "GridArchive":
        """The grid of docs/method.md: side = max extent + 2 × ``reach`` + ``margin`` (m); ``reach``
        is the gripper's fingertip length (``GripperSpec.fingertip_z``, m)."""
        side = float(np.max(obj.extents)) + 2.0 * float(reach) + float(margin)
        return cls(obj.center, side, genome_dim, cell_size=cell_size, rank=rank)

    @property
    def cells(self) -> int:
        return self.dims**3

    def index_of(self, positions: np.ndarray) -> np.ndarray:
        """Flat cell index of each position (n,3); -1 where it lies outside the grid."""
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        ijk = np.floor((p - self.lower) / self.cell_size)
        inside = np.all((ijk >= 0) & (ijk < self.dims), axis=1) & np.all(np.isfinite(p), axis=1)
        ijk = np.where(inside[:, None], ijk, 0).astype(np.int64)
        flat = (ijk[:, 0] * self.dims + ijk[:, 1]) * self.dims + ijk[:, 2]
        return np.where(inside, flat, -1)

    def cell_centers(self, cells: np.ndarray) -> np.ndarray:
        cells = np.asarray(cells, dtype=np.int64)
        i, rem = np.divmod(cells, self.dims * self.dims)
        j, k = np.divmod(rem, self.dims)
        return self.lower + (np.stack([i, j, k], axis=1) + 0.5) * self.cell_size

    # ------------------------------------------------------------------ insertion
    def add(
        self,
        poses: np.ndarray,
        labels: dict[str, np.ndarray],
        rng: np.random.Generator,
        *,
        genomes: np.ndarray | None = None,
        sample_ids: np.ndarray | None = None,
    ) -> "AddResult":
        """Insert a batch in order; return per-row status (NEW, REPLACED, REJECTED, OUTSIDE) and gains.

        ``labels`` needs ``valid``, ``success``, ``fitness``, ``robust``, ``quality`` (n,) arrays, and
        ``hold_estimate`` with ``rank="estimate"`` (NaN where unmeasured, as quality).
        """
        poses = np.asarray(poses, dtype=float)
        n = len(poses)
        cells = self.index_of(poses[:, :3, 3])
        coin = rng.random(n)  # one draw per row, whatever happens
        valid = np.asarray(labels["valid"], bool)
        success = np.asarray(labels["success"], bool)
        fitness = np.asarray(labels["fitness"], np.int8)
        robust = np.asarray(labels["robust"], bool)
        quality = np.asarray(labels["quality"], float)
        est = np.asarray(labels["hold_estimate"], float) if "hold_estimate" in labels else np.full(n, np.nan)
        ranked = est if self.rank == "estimate" else quality
        qkey = np.where(np.isnan(ranked), -1.0, ranked)
        inc_rank = self.estimate if self.rank == "estimate" else self.quality
        g = np.full((n, self.genome_dim), np.nan) if genomes is None else np.asarray(genomes, float)
        ids = np.arange(n) if sample_ids is None else np.asarray(sample_ids, np.int64)
        status = np.zeros(n, np.int8)
        new_success = np.zeros(n, bool)
        new_robust = np.zeros(n, bool)
        for r in range(n):
            c = cells[r]
            if c < 0:
                status[r] = OUTSIDE
                continue
            if not valid[r]:
                continue
            if not self.occupied[c]:
                win, st = True, NEW
            elif success[r] != self.success[c]:
                win, st = bool(success[r]), REPLACED
            elif success[r]:
                inc = (int(self.fitness[c]), int(self.robust[c]), -1.0 if np.isnan(inc_rank[c]) else float(inc_rank[c]))
                win, st = (int(fitness[r]), int(robust[r]), float(qkey[r])) > inc, REPLACED
            else:
                win, st = bool(coin[r] < 0.5), REPLACED
            if win:
                new_success[r] = success[r] and not self.success[c]
                new_robust[r] = robust[r] and not self.robust[c]
                self.occupied[c] = True
                self.valid[c] = True
                self.success[c] = success[r]
                self.fitness[c] = fitness[r]
                self.robust[c] = robust[r]
                self.quality[c] = quality[r]
                self.estimate[c] = est[r]
                self.genome[c] = g[r]
                self.pose[c] = poses[r]
                self.sample[c] = ids[r]
                status[r] = st
        return AddResult(cells=cells, status=status, new_success=new_success, new_robust=new_robust)

    # ------------------------------------------------------------------ views
    def elites(self, *, success_only: bool = False) -> np.ndarray:
        """Flat indices of the occupied (or successful) cells, ascending."""
        return np.flatnonzero(self.success if success_only else self.occupied)

    def stats(self) -> ArchiveStats:
        s = self.success
        q = self.quality[s]
        q = q[~np.isnan(q)]
        return ArchiveStats(
            cells=self.cells,
            filled=int(self.occupied.sum()),
            successful=int(s.sum()),
            robust=int(self.robust.sum()),
            qd_score=float((1 + self.fitness[s].astype(np.int64)).sum()),
            mean_quality=float(q.mean()) if len(q) else float("nan"),
        )
