from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from qdgset.dataset.errors import DatasetError
from qdgset.dataset.graspfile import (
    GraspSet,
    read_grasp_file,
    read_run_attrs,
    remove_stale_temp_files,
    write_grasp_file,
)
from qdgset.errors import QdgsetError

from ._helpers import make_grasps, write_box


def test_round_trip(tmp_path, grasps):
    grasps.run["augmentation"] = np.diag([0.5, 1.0, 1.5])
    grasps.run["core_object"] = "mug"
    grasps.run["protocol_json"] = {"name": "qdg-shake", "version": 1}  # a file written before the run record
    grasps.extra_qualities["acronym/object_in_gripper"] = grasps.labels["success"]
    grasps.obj.name = "box"
    grasps.obj.sha256 = "ab" * 32
    p = write_grasp_file(tmp_path / "grasps" / "box.h5", grasps)
    g = read_grasp_file(p)
    assert g.path == p
    np.testing.assert_array_equal(g.transforms, grasps.transforms)
    assert g.transforms.dtype == np.float64
    for k, v in grasps.labels.items():
        np.testing.assert_array_equal(g.labels[k], v)
    assert g.labels["valid"].dtype == np.int8 and g.labels["quality"].dtype == np.float64
    assert np.isnan(g.labels["quality"]).sum() == np.isnan(grasps.labels["quality"]).sum()
    np.testing.assert_array_equal(g.descriptors, grasps.transforms[:, :3, 3])
    np.testing.assert_array_equal(g.genomes, grasps.genomes)
    np.testing.assert_array_equal(g.extra_qualities["acronym/object_in_gripper"], grasps.labels["success"])
    assert g.obj.file == "../meshes/box.obj" and g.obj.mass == 0.2 and g.obj.name == "box"
    np.testing.assert_array_equal(g.obj.com, [0, 0, 0.01])
    assert g.gripper_type == "panda" and g.gripper_configuration == 0.08
    assert g.run["method"] == "contact-me-scs" and g.run["seed"] == 0 and g.run["core_object"] == "mug"
    np.testing.assert_array_equal(g.run["augmentation"], np.diag([0.5, 1.0, 1.5]))
    assert '"qdg-shake"' in g.run["protocol_settings"] and "protocol_json" not in g.run  # read under the record's key
    assert g.mesh_path() == (tmp_path / "meshes" / "box.obj").resolve()
    assert read_run_attrs(p)["evaluations_total"] == 200
    with h5py.File(p) as f:
        np.testing.assert_array_equal(f["grasps/qualities/flex/object_in_gripper"][()], grasps.labels["robust"])


def test_mesh_path_relative(tmp_path, grasps):
    mesh = write_box(tmp_path / "ds" / "meshes" / "box.obj")
    p = write_grasp_file(tmp_path / "ds" / "grasps" / "box.h5", grasps, mesh_path=mesh)
    g = read_grasp_file(p)
    assert g.obj.file == "../meshes/box.obj"
    assert g.mesh_path() == mesh.resolve()


def test_empty_and_select(tmp_path, grasps):
    arch = grasps.success_archive()
    assert len(arch) == grasps.success.sum() and arch.success.all()
    none = grasps.select(np.zeros(len(grasps), bool))
    p = write_grasp_file(tmp_path / "e.h5", none)
    g = read_grasp_file(p)
    assert len(g) == 0 and g.genomes.shape == (0, 7)
    both = GraspSet.concatenate([grasps, arch])
    assert len(both) == len(grasps) + len(arch)
    assert both.run["evaluations_total"] == 2 * grasps.run["evaluations_total"]
    np.testing.assert_array_equal(both.transforms[len(grasps):], arch.transforms)


def test_acronym_reader_plain_h5py(tmp_path, grasps):
    """Read our file as ACRONYM's loaders do: only their documented keys, plain h5py + trimesh."""
    import trimesh

    mesh = write_box(tmp_path / "meshes" / "box.obj")
    p = write_grasp_file(tmp_path / "grasps" / "box.h5", grasps, mesh_path=mesh)
    # acronym_tools-style load_grasps / load_mesh
    data = h5py.File(str(p), "r")
    T = np.array(data["grasps/transforms"])
    success = np.array(data["grasps/qualities/flex/object_in_gripper"])
    mesh_fname = data["object/file"][()].decode("utf-8")
    mesh_scale = data["object/scale"][()]
    data.close()
    assert T.shape == (len(grasps), 4, 4)
    np.testing.assert_array_equal(success, grasps.labels["robust"])
    mesh_root_dir = os.path.dirname(p)
    obj_mesh = trimesh.load(os.path.join(mesh_root_dir, mesh_fname))
    obj_mesh = obj_mesh.apply_scale(mesh_scale)
    np.testing.assert_allclose(obj_mesh.extents, [0.05, 0.06, 0.08])


def test_missing_run_key_and_bad_values(tmp_path, grasps):
    bad = grasps.copy()
    del bad.run["method"]
    with pytest.raises(ValueError, match="method"):
        write_grasp_file(tmp_path / "x.h5", bad)
    bad = grasps.copy()
    bad.labels["robust"] = bad.labels["robust"].copy()
    i = int(np.flatnonzero(bad.labels["success"] == 0)[0])
    bad.labels["robust"][i] = 1
    with pytest.raises(DatasetError, match="robust=1 but success=0"):
        write_grasp_file(tmp_path / "x.h5", bad)
    bad = grasps.copy()
    bad.transforms[3, :3, :3] *= 2
    with pytest.raises(DatasetError, match="row 3 is not a rotation"):
        write_grasp_file(tmp_path / "x.h5", bad)
    assert not list(tmp_path.iterdir())


def test_corrupt_files(tmp_path, grasps):
    p = write_grasp_file(tmp_path / "g.h5", grasps)
    data = p.read_bytes()
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="trunc.h5"):
        read_grasp_file(trunc)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all" * 10)
    with pytest.raises(QdgsetError, match="not a readable HDF5"):
        read_grasp_file(junk)
    with pytest.raises(DatasetError, match="no such grasp file"):
        read_grasp_file(tmp_path / "missing.h5")
    # a file missing our labels (plain ACRONYM) and one with inconsistent rows
    acr = tmp_path / "acr.h5"
    with h5py.File(acr, "w") as f:
        f["grasps/transforms"] = grasps.transforms
        f["grasps/qualities/flex/object_in_gripper"] = grasps.labels["robust"]
    with pytest.raises(DatasetError, match="import-acronym"):
        read_grasp_file(acr)
    with h5py.File(p, "a") as f:
        del f["grasps/qualities/qdgset/fitness"]
        f["grasps/qualities/qdgset/fitness"] = np.zeros(3, np.int8)
    with pytest.raises(DatasetError, match="fitness.*expected 20 rows"):
        read_grasp_file(p)


def test_atomic_replace_no_leftovers(tmp_path):
    p = tmp_path / "g.h5"
    write_grasp_file(p, make_grasps(10, seed=1))
    write_grasp_file(p, make_grasps(30, seed=2))
    assert len(read_grasp_file(p)) == 30
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.h5"]


def test_atomic_write_killed_mid_write(tmp_path):
    """Kill a writer while it writes a big file: the final name holds the old file, intact."""
    p = tmp_path / "g.h5"
    write_grasp_file(p, make_grasps(5, seed=1))
    old = p.read_bytes()
    script = textwrap.dedent(
        f"""
        import sys, numpy as np
        sys.path.insert(0, {str(os.path.dirname(os.path.dirname(__file__)))!r})
        import h5py
        from qdgset.dataset import graspfile
        from dataset._helpers import make_grasps
        real = graspfile._write_h5
        def slow(f, g, c):
            real(f, g, c)
            f.flush()
            print("writing", flush=True)
            import time; time.sleep(60)
        graspfile._write_h5 = slow
        graspfile.write_grasp_file({str(p)!r}, make_grasps(2000, seed=3))
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"
        temps = list(tmp_path.glob(".g.h5.*.tmp"))
        assert len(temps) == 1 and temps[0].stat().st_size > 0
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert p.read_bytes() == old
    assert len(read_grasp_file(p)) == 5
    # the orphaned temporary file is not a grasp file by name and can be swept
    assert remove_stale_temp_files(tmp_path, older_than_s=3600) == []
    os.utime(temps[0], (time.time() - 7200, time.time() - 7200))
    assert remove_stale_temp_files(tmp_path) == temps
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.h5"]
