"""qdg-shake@2's physics fixes, each with the case that would have caught the defect, and @3's
shorter timeline (docs/protocols.md)."""

from __future__ import annotations

import json
from dataclasses import asdict

import mujoco
import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.grippers import panda
from qdgset.objects.prepare import prepare_object
from qdgset.sim.collision import PenetrationScreen
from qdgset.sim.protocol import DEFAULT_PROTOCOL, PROTOCOLS, QDG_SHAKE_1, QDG_SHAKE_2, QDG_SHAKE_3, QDG_SHAKE_4, Protocol, get_protocol
from qdgset.sim.scene import build_scene
from qdgset.sim.trial import Evaluator, object_qpos

DOWN = np.array([0.0, 0.0, -1.0])
X = np.array([1.0, 0.0, 0.0])


def box(extents, mass=0.1, friction=1.0):
    return prepare_object(trimesh.creation.box(extents=extents), mass=mass, friction=friction, name="box")


@pytest.fixture(scope="module")
def cube():
    return box([0.05, 0.05, 0.05], mass=0.2)


def _closed(ev: Evaluator, T: np.ndarray) -> tuple[mujoco.MjModel, mujoco.MjData, np.ndarray]:
    """Model, data and state after the closing stage of one pose."""
    st0 = ev._states_for(object_qpos(T[None]))
    steps = np.zeros(1, np.int64)
    if ev.protocol.close_check > 0:
        st = ev._close_event_driven(st0, None, steps, {})
    else:
        st = ev._rollout(st0, ev._controls["close"])
    m = ev.scene.model
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, st[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(m, d)
    return m, d, st[0]


def test_versions_and_names():
    assert get_protocol("qdg-shake") is QDG_SHAKE_4 and DEFAULT_PROTOCOL == "qdg-shake@4"
    assert get_protocol("qdg-shake@3") is QDG_SHAKE_3
    assert get_protocol("qdg-shake@1") is QDG_SHAKE_1
    assert get_protocol("qdg-shake@2") is QDG_SHAKE_2
    assert get_protocol("qdg-shake-fine") == QDG_SHAKE_4.with_(name="qdg-shake-fine", timestep=0.0005)
    with pytest.raises(ConfigError):
        get_protocol("qdg-shake@9")
    with pytest.raises(ConfigError):
        get_protocol("nosuch")
    for p in PROTOCOLS.values():  # every registered protocol round-trips through its stored JSON
        assert Protocol.from_json(p.to_json()) == p


def test_v1_settings_are_unchanged():
    """@1 is kept for reproducing the paper: the settings added for @2 default to @1's behaviour."""
    d = json.loads(QDG_SHAKE_1.to_json())
    assert (d["timestep"], d["close_time"], d["settle_time"], d["shake_time"], d["shake_distance"]) == (0.001, 0.2, 0.04, 0.8, 0.2)
    assert d["solver_margin"] == d["contact_dist"] == 0.001
    assert d["gravity"] == 0 and d["close_check"] == 0 and d["hold_time"] == 0 and not d["multiccd"]
    # A file written before these settings existed still reads as @1.
    old = {k: v for k, v in d.items() if k not in ("solver_margin", "gravity", "gravity_frame", "gravity_dir", "hold_time",
                                                  "hold_max_slip", "hold_checks", "approach_gap", "close_check",
                                                  "solver_iterations", "solver_tolerance", "ccd_iterations", "multiccd",
                                                  "bullet_friction_anchor")}
    assert Protocol.from_json(json.dumps(old)) == QDG_SHAKE_1


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError):
        Evaluator(box([0.05, 0.05, 0.05]), QDG_SHAKE_2.with_(gravity_frame="world"))
    with pytest.raises(ConfigError):
        Evaluator(box([0.05, 0.05, 0.05]), QDG_SHAKE_2.with_(hold_max_slip=-1.0))


def test_pads_push_only_where_they_touch(cube):
    """@1's 1 mm skin: MuJoCo adds both geoms' margins and every contact inside them is active, so the
    pads carried their force ~0.9 mm off the surface. @2: the pads rest on the faces."""
    T = panda.grasp_pose([0, 0, 0], DOWN, X)
    pad = float(panda.hand_geometry().finger_left[:, 0].min())  # pad face x at q = 0
    touching_q = 0.025 - pad
    for protocol, lo, hi in ((QDG_SHAKE_1, 0.0006, 0.0011), (QDG_SHAKE_2, -0.0005, 0.0001)):
        ev = Evaluator(cube, protocol)
        m, d, _ = _closed(ev, T)
        q = d.qpos[ev._finger_qpos[0]]
        assert lo < q - touching_q < hi, (protocol.id, q - touching_q)
        active = [d.contact[i].dist for i in range(d.ncon) if d.contact[i].efc_address >= 0]
        assert active and (max(active) <= 0.0) == (protocol is QDG_SHAKE_2)


def test_a_palm_that_just_touches_does_not_push(cube):
    """A valid pose whose palm sits on the top face: @2 leaves the object where it is while closing."""
    palm = float(panda.hand_geometry().hand[:, 2].max())  # the palm face, z in the gripper frame
    T = panda.grasp_pose([0, 0, 0.025 + palm + 0.0001], DOWN, X, tcp_z=0.0)  # palm 0.1 mm above the face
    ev = Evaluator(cube, QDG_SHAKE_2)
    assert ev.evaluate(T[None], dr_trials=0).valid[0]
    st0 = ev._states_for(object_qpos(T[None]))
    st = ev._rollout(st0, ev._controls["close"][:20])
    sl = ev.scene.object_qpos
    moved = np.linalg.norm(st[0, 1 + sl.start : 4 + sl.start] - st0[0, 1 + sl.start : 4 + sl.start])
    assert moved < 1e-6
    # @1's skin pushed it away (~0.8 mm in 20 ms)
    ev1 = Evaluator(cube, QDG_SHAKE_1)
    st1 = ev1._rollout(ev1._states_for(object_qpos(T[None])), ev1._controls["close"][:20])
    assert np.linalg.norm(st1[0, 1 + sl.start : 4 + sl.start] - st0[0, 1 + sl.start : 4 + sl.start]) > 1e-4


def test_randomised_model_is_the_model_compiled_at_that_mass(cube):
    """Mass randomisation must update what the compiler derived from the mass (mj_setConst)."""
    ev = Evaluator(cube, QDG_SHAKE_2)
    heavy = build_scene(box([0.05, 0.05, 0.05], mass=0.26), QDG_SHAKE_2).model
    m = ev._randomised_model(0.7, 1.3)
    np.testing.assert_allclose(m.body_mass, heavy.body_mass, rtol=1e-12)
    np.testing.assert_allclose(m.body_subtreemass, heavy.body_subtreemass, rtol=1e-12)
    np.testing.assert_allclose(m.body_invweight0, heavy.body_invweight0, rtol=1e-6)
    np.testing.assert_allclose(m.dof_invweight0, heavy.dof_invweight0, rtol=1e-6)
    assert m.geom_friction[ev.scene.object_geoms, 0] == pytest.approx(0.7 * cube.friction)
    # and nothing leaks back into the evaluator's own model
    assert ev.scene.model.body_mass[ev.scene.object_body] == pytest.approx(0.2)


def test_pre_screen_reach_is_the_protocols_contact_distance(cube):
    ev = Evaluator(cube, QDG_SHAKE_2.with_(contact_dist=0.004))
    assert ev.screen.reach == 0.004
    wide = PenetrationScreen.build(cube.parts, reach=0.05)
    tight = PenetrationScreen.build(cube.parts, reach=0.0)
    T = panda.grasp_pose([0, 0, 0], DOWN, X)
    # Move the hand away until the bounding spheres are 2 cm apart: free for the tight screen only.
    gap = tight.hand_radius + tight.obj_radius + 0.02
    centre = T[:3, :3] @ tight.hand_center + T[:3, 3]
    T2 = T.copy()
    T2[:3, 3] += (gap - np.linalg.norm(centre - tight.obj_center)) * (centre - tight.obj_center) / np.linalg.norm(centre - tight.obj_center)
    assert tight.screen(T2[None])[0][0] and not wide.screen(T2[None])[0][0]


def _poses(n: int = 40) -> np.ndarray:
    """Top-down-ish grasps around the cube: tilted up to ~25°, any roll, pad centre off by up to 2 cm."""
    rng = np.random.default_rng(5)
    out = []
    for _ in range(n):
        a = DOWN + rng.uniform(-0.45, 0.45, 3) * [1, 1, 0]
        roll = rng.uniform(0, np.pi)
        c = np.array([np.cos(roll), np.sin(roll), 0.0])
        out.append(panda.grasp_pose(rng.uniform(-0.02, 0.02, 3) * [1, 1, 0.5] + [0, 0, 0.01], a, c))
    return np.stack(out)


def test_skipping_the_free_closing_travel_keeps_the_labels(cube):
    P = _poses()
    fast = Evaluator(cube, QDG_SHAKE_2).evaluate(P, dr_trials=0)
    full = Evaluator(cube, QDG_SHAKE_2.with_(name="full-close", close_check=0.0, approach_gap=0.0)).evaluate(P, dr_trials=0)
    assert fast.success.sum() >= 10
    np.testing.assert_array_equal(fast.success, full.success)
    assert np.mean(fast.robust == full.robust) >= 0.95
    held = fast.robust & full.robust
    assert fast.steps[held].mean() < full.steps[held].mean()


def test_v3_is_v2_without_the_lift_for_fewer_steps(cube):
    """@3 changes only the trial's timeline (no static lift, 10 ms settling, rest checks every
    10 ms): the same labels as @2 on the cube's poses, each held trial shorter by at least the
    lift and the settling saved."""
    changed = {k for k, v in asdict(QDG_SHAKE_3).items() if asdict(QDG_SHAKE_2)[k] != v}
    assert changed == {"version", "hold_time", "settle_time", "close_check"}
    assert QDG_SHAKE_3.hold_steps == 0 and QDG_SHAKE_2.hold_steps == 50
    P = _poses()
    v2 = Evaluator(cube, QDG_SHAKE_2).evaluate(P, dr_trials=0)
    v3 = Evaluator(cube, QDG_SHAKE_3).evaluate(P, dr_trials=0)
    assert v3.success.sum() >= 10
    np.testing.assert_array_equal(v3.success, v2.success)
    np.testing.assert_array_equal(v3.fitness, v2.fitness)
    held = v3.fitness == 2
    assert np.all(v3.steps[held] <= v2.steps[held] - 50 - 10)
    assert np.all(v3.steps[held] >= 2 * QDG_SHAKE_3.shake_steps)


def test_gravity_pulls_a_slippery_heavy_object_out():
    """1 kg at μ = 0.05: the two pads hold at most 2 · 0.05 · 70 N = 7 N < 9.8 N of weight."""
    heavy = box([0.05, 0.05, 0.05], mass=1.0, friction=0.05)
    T = panda.grasp_pose([0, 0, 0], DOWN, X)
    still = dict(shake_distance=1e-9, shake_angle=1e-9)
    with_g = Evaluator(heavy, QDG_SHAKE_2.with_(name="still", **still)).evaluate(T[None], dr_trials=0)
    without = Evaluator(heavy, QDG_SHAKE_2.with_(name="still-0g", gravity=0.0, **still)).evaluate(T[None], dr_trials=0)
    assert with_g.success[0] and without.success[0]
    assert with_g.fitness[0] == 0 and without.fitness[0] == 2


def test_gravity_is_fixed_in_the_object_frame():
    p = QDG_SHAKE_2
    T = panda.grasp_pose([0, 0, 0], DOWN, X)  # approach = -z of the object: gravity along +z of the hand
    np.testing.assert_allclose(p.gravity_vector(T[None, :3, :3])[0], [0, 0, 9.81], atol=1e-12)
    side = panda.grasp_pose([0, 0, 0], X, np.array([0.0, 1.0, 0.0]))
    g = p.gravity_vector(side[None, :3, :3])[0]
    np.testing.assert_allclose(side[:3, :3] @ g, [0, 0, -9.81], atol=1e-12)  # back in the object frame
    q = p.with_(gravity_frame="gripper", gravity_dir=(0.0, 0.0, 1.0))
    np.testing.assert_allclose(q.gravity_vector(side[None, :3, :3])[0], [0, 0, 9.81], atol=1e-12)


def test_a_trial_that_goes_unstable_is_not_held(cube, monkeypatch):
    """MuJoCo resets the data of a rollout that blows up (time back to 0, the hand shut at the
    origin): such a state must count as a failure, never be judged as a grasp."""
    T = panda.grasp_pose([0, 0, 0], DOWN, X)
    ev = Evaluator(cube, QDG_SHAKE_2)
    assert ev.evaluate(T[None], dr_trials=0).robust[0]
    real = ev._rollout
    calls = {"n": 0}

    def blow_up_in_the_shakes(states, control, models=None, force=None):
        out = real(states, control, models, force)
        if force is not None:  # the weight is on: a shake stage
            calls["n"] += 1
            out = out.copy()
            out[:, 0] = 0.0  # what mj_resetData leaves
        return out

    monkeypatch.setattr(ev, "_rollout", blow_up_in_the_shakes)
    r = ev.evaluate(T[None], dr_trials=0)
    assert calls["n"] >= 1 and r.success[0] and r.fitness[0] == 0 and not r.robust[0]
    assert r.timings["unstable"] == 1
