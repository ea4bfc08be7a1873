"""Domain-randomisation noise for re-trials, drawn per (seed, grasp, re-trial) (docs/protocols.md).

Each re-trial's noise comes from its own generator seeded by ``(seed, grasp key, re-trial index)``,
so a grasp's quality never depends on which other grasps share its batch, or on their order.
Orientation noise is a rotation matrix (axis uniform on the sphere, angle ~ N(0, σ)), never noise
added to quaternion components.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from qdgset.sim.protocol import Protocol


@dataclass
class Perturbations:
    """Noise for n grasps × k re-trials: positions (n,k,3) m, rotations (n,k,3,3), factors (n,k)."""

    positions: np.ndarray
    rotations: np.ndarray
    friction: np.ndarray
    mass: np.ndarray


def dr_perturbations(keys: np.ndarray, seed: int, k: int, protocol: Protocol, first: int = 0) -> Perturbations:
    """Noise for each grasp key and re-trial index ``first .. first+k-1`` under ``protocol``'s ranges
    (re-trial ``j``'s noise is the same whichever ``first`` asks for it)."""
    n = len(keys)
    pos = np.empty((n, k, 3))
    rotvec = np.empty((n, k, 3))
    fr = np.empty((n, k))
    ma = np.empty((n, k))
    flo, fhi = protocol.dr_friction_range
    mlo, mhi = protocol.dr_mass_range
    for i, key in enumerate(keys):
        for j in range(k):
            rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(key), first + j])
            pos[i, j] = rng.normal(0.0, protocol.dr_position_sigma, 3)
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis) + 1e-300
            rotvec[i, j] = axis * rng.normal(0.0, protocol.dr_orientation_sigma)
            fr[i, j] = rng.uniform(flo, fhi)
            ma[i, j] = rng.uniform(mlo, mhi)
    rot = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(n, k, 3, 3)
    return Perturbations(pos, rot, fr, ma)
