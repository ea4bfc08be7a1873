from __future__ import annotations

import numpy as np
import pytest

from qdgset.errors import ConfigError
from qdgset.grippers import panda
from qdgset.search import geometry as geo
from qdgset.grippers.spec import panda_spec
from qdgset.search.geometry import antipodal_depth
from qdgset.search.spaces import make_space


def _rigid(poses):
    R = poses[:, :3, :3]
    assert np.allclose(R @ np.transpose(R, (0, 2, 1)), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(poses[:, 3], [0, 0, 0, 1])


def test_surface_samples_fixed_and_outward(box_obj):
    a = geo.SurfaceSamples.of(box_obj.mesh)
    b = geo.SurfaceSamples.of(box_obj.mesh)
    assert a.points.shape == (geo.DEFAULT_SURFACE_SAMPLES, 3)
    assert np.array_equal(a.points, b.points)
    # outward normals of a box centred at the origin
    assert np.all(np.einsum("ij,ij->i", a.points, a.normals) > 0)


@pytest.mark.parametrize("name", ["contact", "approach", "normal"])
def test_contact_geometry(box_obj, rng, name):
    sp = make_space(name, box_obj)
    g = sp.random(400, rng)
    poses, ok = sp.to_poses(g)
    assert ok.all()
    _rigid(poses)
    idx = sp.samples.snap(sp._box_point(g[:, :3]))
    p, n = sp.samples.points[idx], sp.samples.normals[idx]
    z = poses[:, :3, 2]
    w = poses[:, :3, 3]
    # the approach axis passes through the contact point, which sits between palm and fingertips
    depth = np.einsum("ij,ij->i", p - w, z)
    assert np.allclose(np.linalg.norm(np.cross(p - w, z), axis=1), 0.0, atol=1e-9)
    assert np.all(depth >= panda.PALM_Z - 1e-9) and np.all(depth <= panda.FINGERTIP_Z + 1e-9)
    tilt = np.arccos(np.clip(np.einsum("ij,ij->i", z, -n), -1, 1))
    assert tilt.max() <= sp.nu_max + 1e-9
    if name in ("approach", "normal"):
        assert tilt.max() <= np.pi / 4 + 1e-9
        # the normal space's tilt ν = π/4 · t²: its median is a quarter of the range, not a half
        assert abs(np.median(tilt) - (np.pi / 4) * (0.25 if name == "normal" else 0.5)) < 0.06
        back = sp.from_poses(poses)
        assert np.allclose(back[:, 3], g[:, 3], atol=1e-6)
    else:
        assert tilt.max() > np.pi / 2  # the contact space tilts up to π


def test_contact_genes_map_to_ranges(box_obj):
    sp = make_space("contact", box_obj)
    g = np.zeros((1, 7))
    g[0, 3] = -1.0  # nu = 0: approach along -n
    g[0, 4] = -1.0  # d = 0: contact point at the palm
    poses, _ = sp.to_poses(g)
    idx = sp.samples.snap(sp._box_point(g[:, :3]))
    assert np.allclose(poses[0, :3, 2], -sp.samples.normals[idx[0]])
    assert np.allclose(poses[0, :3, 3] + panda.PALM_Z * poses[0, :3, 2], sp.samples.points[idx[0]])
    g[0, 4] = 1.0  # d = 0.046: contact point at the fingertips
    poses, _ = sp.to_poses(g)
    assert np.allclose(poses[0, :3, 3] + panda.FINGERTIP_Z * poses[0, :3, 2], sp.samples.points[idx[0]])


def test_contact_inverse_round_trip(box_obj, rng):
    sp = make_space("approach", box_obj)
    g = sp.random(200, rng)
    g[:, 4] = rng.uniform(-0.8, 0.8, 200)
    poses, _ = sp.to_poses(g)
    g2 = sp.from_poses(poses)
    ok = ~np.isnan(g2).any(axis=1)
    assert ok.mean() > 0.9
    p2, _ = sp.to_poses(g2[ok])
    assert np.abs(p2 - poses[ok]).max() < 1e-6


def test_antipodal_pairs(box_obj, rng):
    sp = make_space("antipodal", box_obj)
    g = sp.random(500, rng)
    poses, ok = sp.to_poses(g)
    assert 0.2 < ok.mean() < 1.0  # the 10 cm side of the box is too wide for the hand
    _rigid(poses)
    okp, p2, n2, width = sp.samples.antipodal()
    idx = sp.samples.snap(sp._box_point(g[:, :3]))
    assert np.all(ok == okp[idx])
    p1 = sp.samples.points[idx[ok]]
    q = p2[idx[ok]]
    x = poses[ok, :3, 0]
    assert np.allclose(np.abs(np.einsum("ij,ij->i", x, geo.normalize(q - p1))), 1.0)
    assert np.all(width[idx[ok]] <= 0.08 + 1e-12)
    mid = 0.5 * (p1 + q)
    depth = np.einsum("ij,ij->i", mid - poses[ok, :3, 3], poses[ok, :3, 2])
    lo, hi = antipodal_depth(panda_spec())
    assert np.all((depth >= lo - 1e-9) & (depth <= hi + 1e-9))


def test_raw_space_ball_and_inverse(box_obj, rng):
    sp = make_space("raw", box_obj)
    g = sp.random(300, rng)
    poses, ok = sp.to_poses(g)
    assert ok.all()
    _rigid(poses)
    r = np.linalg.norm(poses[:, :3, 3] - box_obj.center, axis=1)
    assert r.max() <= sp.radius + 1e-12
    g2 = sp.from_poses(poses)
    p2, _ = sp.to_poses(g2)
    assert np.abs(p2 - poses).max() < 1e-6


def test_bad_genomes_and_space_names(box_obj):
    with pytest.raises(ConfigError):
        make_space("nope", box_obj)
    with pytest.raises(ConfigError):
        make_space("contact", box_obj).to_poses(np.zeros((3, 5)))


def test_uniform_rotations_are_uniform(rng):
    R = geo.uniform_rotations(20000, rng)
    assert np.allclose(R @ np.transpose(R, (0, 2, 1)), np.eye(3), atol=1e-9)
    # the z axes of uniform rotations are uniform on the sphere: mean ~ 0, E[z_i^2] = 1/3
    z = R[:, :, 2]
    assert np.abs(z.mean(0)).max() < 0.03
    assert np.abs((z**2).mean(0) - 1 / 3).max() < 0.02


def test_search_layer_does_not_import_dataset():
    import subprocess
    import sys

    code = "import sys, qdgset.search, qdgset.search.methods; print(sorted(m for m in sys.modules if m.startswith('qdgset.dataset') or m.startswith('qdgset.pipeline')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_elementary_rotations_are_exact_cos_sin():
    """Entries are cos/sin bit for bit (a quaternion route differs in the last bit, which changes
    what a seeded search finds), and agree with SciPy's to rounding."""
    from scipy.spatial.transform import Rotation

    a = np.random.default_rng(3).uniform(-7, 7, 500)
    c, s = np.cos(a), np.sin(a)
    for f, (i, j), axis in ((geo.rot_x, (1, 2), "x"), (geo.rot_y, (2, 0), "y"), (geo.rot_z, (0, 1), "z")):
        R = f(a)
        assert np.array_equal(R[:, i, i], c) and np.array_equal(R[:, i, j], -s) and np.array_equal(R[:, j, i], s)
        assert np.allclose(R, Rotation.from_euler(axis, a[:, None]).as_matrix(), atol=1e-12)
