"""``qdgset bench forceclosure``: DexGraspBench's force-closure test on physical cases (the shipped
Allegro; skipped where ../shared/hands is absent) and the command on a small hand grasp file."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qdgset.bench.forceclosure import (DIRECTIONS, DRIVES, FALLBACK_DRIVE, ForceClosureScene, ForceClosureTest,
                                       dexgraspbench_drive)
from qdgset.errors import ConfigError
from qdgset.grippers.hand import load_hand
from qdgset.objects.prepare import prepare_object
from qdgset.sim.hand_trial import HandEvaluator

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hands_helpers import hand_yaml  # noqa: E402

#: A 35 mm sphere 4 cm out of the Allegro's palm face and 4 cm along its fingers: a power grasp.
CENTRE, RADIUS = (0.04, 0.0, 0.04), 0.035


def at(centre) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = -np.asarray(centre, float)
    return T[None]


@pytest.fixture(scope="module")
def allegro(tmp_path_factory):
    return load_hand(hand_yaml("allegro_right", tmp_path_factory.mktemp("allegro")))


@pytest.fixture(scope="module")
def sphere():
    return prepare_object(trimesh.creation.icosphere(radius=RADIUS, subdivisions=2), mass=0.1, name="sphere")


@pytest.fixture(scope="module")
def power(allegro):
    """A DexGraspBench-style power grasp of the sphere: ``grasp`` where the fingers come to rest on
    the sphere held still (qdg-hand@2 closing on a 1 t sphere), ``pregrasp`` 0.05 rad more open,
    ``squeeze`` 0.05 rad further towards the synergy's targets."""
    heavy = prepare_object(trimesh.creation.icosphere(radius=RADIUS, subdivisions=2), mass=1000.0, name="sphere")
    k = [s.name for s in allegro.synergies].index("power")
    res = HandEvaluator(heavy, allegro).evaluate(at(CENTRE), k, dr_trials=0)
    grasp = res.q_grasp
    return {"open": res.q_pregrasp, "pregrasp": grasp - np.clip(grasp - res.q_pregrasp, -0.05, 0.05), "grasp": grasp,
            "squeeze": grasp + np.clip(res.q_squeeze - grasp, -0.05, 0.05)}


def run(hand, obj, q, centre=CENTRE, **test):
    return ForceClosureScene(obj, hand, ForceClosureTest(**test)).run(at(centre), q["pregrasp"], q["grasp"], q["squeeze"])


def test_power_grasp_holds_against_the_six_pushes(allegro, sphere, power):
    r = run(allegro, sphere, power)
    assert r.passed[0] and r.cause[0] == "" and r.direction_passed[0].all()
    assert r.push == pytest.approx(1.0) and r.mass == pytest.approx(0.1)  # 10 N/kg × 0.1 kg, DexGraspBench's
    assert np.all(r.translation[0] < 0.05) and np.all(r.rotation[0] < 15.0)
    assert r.penetration_open[0] <= 0.01


def test_open_hand_does_not_hold(allegro, sphere, power):
    opened = {k: power["open"] for k in ("pregrasp", "grasp", "squeeze")}
    r = run(allegro, sphere, opened)
    assert not r.passed[0] and r.cause[0] in ("moved", "turned")
    assert (~r.direction_passed[0]).sum() >= 4  # the palm stops one push at most, nothing holds the others


def test_a_push_far_above_friction_breaks_the_grasp(allegro, sphere, power):
    r = run(allegro, sphere, power, force=200.0)
    assert not r.passed[0] and r.cause[0] == "moved"
    assert (~r.direction_passed[0]).sum() >= 3


def test_the_push_scales_with_the_test_mass(allegro, sphere):
    sc = ForceClosureScene(sphere, allegro, ForceClosureTest(mass=0.25))
    assert sc.mass == pytest.approx(0.25) and sc.push(sc.mass) == pytest.approx(2.5)
    assert sc.model.body_mass[sc.object_body] == pytest.approx(0.25)
    own = ForceClosureScene(sphere, allegro, ForceClosureTest(mass=None))
    assert own.mass == pytest.approx(sphere.mass)


def test_penetrating_pose_is_flagged_and_not_simulated(allegro, sphere, power):
    r = run(allegro, sphere, power, centre=(0.0, 0.0, 0.0))  # the sphere's centre on the palm face
    assert not r.passed[0] and r.cause[0] == "penetrated"
    assert r.penetration_open[0] > 0.01 and np.isnan(r.translation[0]).all() and r.steps == 0


def test_batched_rows_are_independent_and_deterministic(allegro, sphere, power):
    poses = np.concatenate([at(CENTRE), at((0.0, 0.0, 0.0)), at(CENTRE)])
    q = {k: np.repeat(v, 3, axis=0) for k, v in power.items()}
    q["grasp"][2] = q["squeeze"][2] = q["pregrasp"][2] = power["open"][0]  # the third opened
    sc = ForceClosureScene(sphere, allegro, ForceClosureTest(), chunk=2)
    a = sc.run(poses, q["pregrasp"], q["grasp"], q["squeeze"])
    b = ForceClosureScene(sphere, allegro, ForceClosureTest(), chunk=5).run(poses[::-1], q["pregrasp"][::-1], q["grasp"][::-1],
                                                                          q["squeeze"][::-1])
    assert list(a.cause) == ["", "penetrated", a.cause[2]] and a.passed.tolist() == [True, False, False]
    np.testing.assert_array_equal(a.translation, b.translation[::-1])
    np.testing.assert_array_equal(a.rotation, b.rotation[::-1])
    single = run(allegro, sphere, power)
    np.testing.assert_array_equal(single.translation[0], a.translation[0])


def test_scene_has_dexgraspbench_settings(allegro, sphere):
    import mujoco

    sc = ForceClosureScene(sphere, allegro)
    m = sc.model
    assert m.opt.timestep == pytest.approx(0.004) and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.noslip_iterations == 2 and m.opt.impratio == pytest.approx(10.0) and not m.opt.gravity.any()
    g = sc.hand_geom | sc.obj_geom
    np.testing.assert_allclose(m.geom_friction[g, :2], [[0.6, 0.02]] * int(g.sum()))
    np.testing.assert_allclose(m.geom_solref[sc.hand_geom], [[0.005, 1.0]] * int(sc.hand_geom.sum()))
    assert (m.geom_priority[g] == 0).all() and (m.geom_condim[g] == 4).all()
    assert dexgraspbench_drive(allegro) is DRIVES["allegro"]
    np.testing.assert_allclose(m.actuator_gainprm[sc.act, 0], 5.0)
    assert not m.actuator_forcelimited[sc.act].any()
    np.testing.assert_allclose(np.abs(DIRECTIONS).sum(axis=0), [2, 2, 2])


def test_fallback_drive_and_bad_settings(allegro):
    class Other:
        name, model_path = "my_hand", Path("/x/my_hand/hand.xml")

    assert dexgraspbench_drive(Other) is FALLBACK_DRIVE
    for bad in ({"mass": -1.0}, {"force": -2.0}, {"drive": "x"}, {"reference": "y"}, {"kp": 0.0}):
        with pytest.raises(ConfigError):
            ForceClosureTest(**bad).validate()


def test_targets_refuses_a_folder_without_grasp_files(tmp_path):
    from qdgset.bench.forceclosure import targets

    with pytest.raises(ConfigError, match="neither a dataset"):
        targets([str(tmp_path)])
    (tmp_path / "b.h5").write_bytes(b"")
    (tmp_path / "a.h5").write_bytes(b"")
    assert [e["name"] for e in targets([str(tmp_path)])] == ["a", "b"]


@pytest.mark.slow
def test_command_on_a_hand_grasp_file(allegro, sphere, power, tmp_path, capsys):
    """The command on a grasp file written the way the search writes one (three grasps, two robust)."""
    from qdgset.cli import main
    from qdgset.dataset.graspfile import write_grasp_file
    from qdgset.dataset.grasps import GraspSet, ObjectInfo

    mesh = tmp_path / "sphere.stl"
    trimesh.creation.icosphere(radius=RADIUS, subdivisions=2).export(mesh)
    n = 3
    poses = np.concatenate([at(CENTRE), at((0.0, 0.0, 0.0)), at(CENTRE)])  # T_object_G, as a file holds them
    labels = {"valid": np.array([1, 1, 1]), "touched": np.ones(n), "success": np.ones(n), "fitness": np.full(n, 2),
              "robust": np.array([1, 1, 0]), "quality": np.ones(n)}
    hand = {"joint_names": allegro.joints, "synergy_names": tuple(s.name for s in allegro.synergies),
            "synergy": np.zeros(n, int), "pregrasp_qpos": np.repeat(power["pregrasp"], n, 0),
            "grasp_qpos": np.repeat(power["grasp"], n, 0), "squeeze_qpos": np.repeat(power["squeeze"], n, 0)}
    g = GraspSet(transforms=poses, labels=labels, obj=ObjectInfo(file="sphere.stl", mass=0.1, friction=1.0),
                 run={"method": "test", "protocol": "qdg-hand@2", "seed": 0, "evaluations_total": n,
                      "evaluations_valid_first": n, "elapsed_s": 0.0, "gripper_json": allegro.to_json()},
                 descriptors=np.zeros((n, 3)), gripper_type=allegro.type, hand=hand)
    f = tmp_path / "sphere_allegro.h5"
    write_grasp_file(f, g, mesh_path=mesh)
    out = tmp_path / "fc.json"
    assert main(["bench", "forceclosure", str(f), "--grasps", "recorded", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "sphere_allegro" in text and "pooled per hand" in text
    doc = json.loads(out.read_text())
    row = doc["files"][0]
    assert (row["tested"], row["passed"], row["penetrated"]) == (2, 1, 1)
    assert doc["hands"][0]["hand"] == "allegro_right" and doc["test"]["max_rotation_deg"] == 15.0
    assert [r["row"] for r in doc["grasps"][str(f)]] == [0, 1]


def test_settled_grasps_are_the_search_s_own_closing(allegro, tmp_path, capsys):
    """``--grasps settled`` (the default): a file's grasps where the fingers came to rest on the object;
    a file without rest poses has its nominal closings run again, and they land where the file says."""
    from qdgset.cli import main
    from qdgset.dataset.graspfile import read_grasp_file, write_grasp_file
    from qdgset.dataset.grasps import GraspSet, ObjectInfo
    from qdgset.dataset.runrecord import hand_block

    mesh = tmp_path / "sphere.stl"
    trimesh.creation.icosphere(radius=RADIUS, subdivisions=2).export(mesh)
    obj = prepare_object(str(mesh), mass=0.1)
    ev = HandEvaluator(obj, allegro)
    poses = at(CENTRE)
    ev.assign(poses, [[s.name for s in allegro.synergies].index("power")])
    res = ev.evaluate(poses, dr_trials=0)
    assert res.success[0]
    labels = {**{k: np.asarray(v) for k, v in res.labels().items()}, "robust": np.ones(1, np.int8)}
    g = GraspSet(transforms=poses, labels=labels, obj=ObjectInfo(file="sphere.stl", mass=0.1, friction=1.0),
                 run={"method": "test", "protocol": ev.protocol.id, "protocol_settings": ev.protocol.to_json(), "seed": 0,
                      "evaluations_total": 1, "evaluations_valid_first": 1, "elapsed_s": 0.0,
                      "gripper_json": allegro.to_json()},
                 descriptors=np.zeros((1, 3)), gripper_type=allegro.type, hand=hand_block(ev, poses))
    for name, keep in (("with_rest.h5", True), ("without_rest.h5", False)):
        h = dict(g.hand)
        if not keep:
            del h["rest_transforms"]
        f = tmp_path / name
        write_grasp_file(f, GraspSet(**{**g.__dict__, "hand": h, "path": None}), mesh_path=mesh)
        assert ("rest_transforms" in read_grasp_file(f).hand) == keep
        out = tmp_path / f"{name}.json"
        assert main(["bench", "forceclosure", str(f), "--json", str(out)]) == 0
        assert "0 of 1 rows then rested elsewhere" in capsys.readouterr().out
        row = json.loads(out.read_text())["files"][0]
        assert (row["tested"], row["passed"], row["penetrated"]) == (1, 1, 0), row
