"""IK, workspace map and trajectory of the simulated Panda (no ROS)."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mujoco_sim_node.ik import IKConfig, PandaIK
from mujoco_sim_node.robot import (JOINT_ACCELERATION_LIMIT_RAD_S2, JOINT_LOWER_RAD, JOINT_UPPER_RAD,
                                   JOINT_VELOCITY_LIMIT_RAD_S, READY_POSE_RAD)
from mujoco_sim_node.scene import build_scene
from mujoco_sim_node.trajectory import JointTrajectory, QuinticSegment
from mujoco_sim_node.workspace import DEFAULT_BOX_MAX_M, DEFAULT_BOX_MIN_M, WorkspaceMap


@pytest.fixture(scope="module")
def ik():
    return PandaIK()


@pytest.fixture(scope="module")
def scene():
    return build_scene()


def _mujoco_fk(scene, q):
    d = mujoco.MjData(scene.model)
    d.qpos[scene.arm_qpos_adr] = q
    mujoco.mj_kinematics(scene.model, d)
    return d.xpos[scene.ee_body_id].copy()


@pytest.mark.parametrize("box", [(DEFAULT_BOX_MIN_M, DEFAULT_BOX_MAX_M),
                                 ((0.30, 0.03, 0.20), (0.70, 0.60, 0.55))], ids=["default_box", "seed_authors_box"])
def test_ik_reaches_targets_across_the_box_checked_by_mujoco_fk(ik, scene, box):
    lo, hi = np.asarray(box[0]), np.asarray(box[1])
    grid = np.stack(np.meshgrid(*[np.linspace(lo[i], hi[i], 4) for i in range(3)], indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    targets = np.concatenate([grid, lo + rng.random((16, 3)) * (hi - lo)])
    errors, pointing = [], []
    for t in targets:  # cold start from the ready pose
        r = ik.solve(t)
        assert r.reachable, f"target {t} reported unreachable ({r.position_error_m * 1000:.2f} mm)"
        assert np.all(r.q_rad >= JOINT_LOWER_RAD) and np.all(r.q_rad <= JOINT_UPPER_RAD), r.q_rad
        errors.append(np.linalg.norm(_mujoco_fk(scene, r.q_rad) - t))
        pointing.append(r.pointing_error_rad)
    errors = np.array(errors)
    assert errors.max() < 1e-3, f"worst MuJoCo-FK error {errors.max() * 1000:.3f} mm"
    # the secondary task: the hand points down (within 5 deg) over most of the box; only the high far
    # corners need it to tilt
    share_down = np.mean(np.degrees(pointing) < 5.0)
    assert share_down >= (0.9 if box[0] == DEFAULT_BOX_MIN_M else 0.6), share_down


def test_ik_warm_start_follows_a_path_within_1mm(ik, scene):
    s = np.linspace(0, 1, 60)
    path = np.column_stack([0.45 + 0.1 * np.cos(2 * np.pi * s), 0.2 * np.sin(2 * np.pi * s), 0.35 + 0.1 * s])
    q = None
    iters = []
    for p in path:
        r = ik.solve(p, q)
        if q is not None:
            assert np.max(np.abs(r.q_rad - q)) < 0.3, "warm-started solution jumped to another branch"
        q = r.q_rad
        iters.append(r.iterations)
        assert np.linalg.norm(_mujoco_fk(scene, q) - p) < 1e-3
    assert np.median(iters) < 30, f"warm start does not help: median {np.median(iters)} iterations"


def test_ik_unreachable_returns_closest_point_inside_limits(ik):
    target = np.array([1.6, 0.0, 0.4])  # the Panda reaches about 0.95 m from its shoulder
    r = ik.solve(target)
    assert not r.reachable
    assert np.all(r.q_rad >= JOINT_LOWER_RAD) and np.all(r.q_rad <= JOINT_UPPER_RAD)
    # closest: the arm is stretched toward it, about 1.6 - 0.95 m away, not left at the ready pose
    assert 0.55 < r.position_error_m < 0.75, r.position_error_m
    p_ready, _ = ik.forward(READY_POSE_RAD)
    assert r.position_error_m < np.linalg.norm(target - p_ready) - 0.3
    with pytest.raises(ValueError, match="target_m must be 3 finite"):
        ik.solve([np.nan, 0.0, 0.3])
    with pytest.raises(ValueError, match="tolerance_m"):
        IKConfig(tolerance_m=-1).validate()


def test_workspace_map_fits_range_into_box_and_clamps():
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.05, 0.05, 500), rng.uniform(0.05, 0.40, 500), rng.uniform(0.0, 0.12, 500)])
    wm = WorkspaceMap.fit(pts)
    mapped, clamped = wm.apply(pts)
    assert np.all(mapped >= wm.box_min_m - 1e-12) and np.all(mapped <= wm.box_max_m + 1e-12)
    assert clamped.mean() < 0.02  # only the 1 % beyond the fitted percentiles
    # a reach along the tracker's y lands along the robot's y, at human scale (max_scale 1)
    assert np.allclose(wm.scale, 1.0)
    span = mapped.max(0) - mapped.min(0)
    assert span[1] > 0.3 and span[0] < 0.12, span
    # shape preserved: distances scale uniformly
    d_src = np.linalg.norm(pts[1] - pts[0])
    d_dst = np.linalg.norm(wm.apply(pts[1])[0] - wm.apply(pts[0])[0]) if not clamped[:2].any() else d_src
    assert abs(d_dst - d_src) < 1e-9
    far, c = wm.apply(np.array([5.0, 5.0, 5.0]))
    assert c and np.allclose(far, wm.box_max_m)
    # round trip through JSON, inverse
    wm2 = WorkspaceMap.from_dict(wm.to_dict())
    assert np.allclose(wm2.apply(pts)[0], mapped)
    assert np.allclose(wm.inverse(wm.apply(pts[:5])[0]), pts[:5], atol=1e-9) or clamped[:5].any()
    with pytest.raises(ValueError, match="positive width"):
        WorkspaceMap(source_min_m=(0, 0, 0), source_max_m=(1, 0, 1))
    with pytest.raises(ValueError, match="axes"):
        WorkspaceMap(source_min_m=(0, 0, 0), source_max_m=(1, 1, 1), axes=("x", "x", "z"))


def test_per_axis_map_fills_the_box():
    wm = WorkspaceMap(source_min_m=(0, 0, 0), source_max_m=(0.1, 0.2, 0.4), uniform_scale=False, max_scale=100)
    lo, _ = wm.apply(np.zeros(3))
    hi, _ = wm.apply(np.array([0.1, 0.2, 0.4]))
    assert np.allclose(lo, wm.box_min_m) and np.allclose(hi, wm.box_max_m)


def test_quintic_rest_to_rest_is_minimum_jerk():
    seg = QuinticSegment.plan(0.0, 2.0, [0.0], [0.0], [0.0], [1.0], [0.0], [0.0])
    for s in (0.25, 0.5, 0.75):
        p, v, _ = seg.sample(2.0 * s)
        assert p[0] == pytest.approx(10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5, abs=1e-12)
    assert seg.peaks()[0][0] == pytest.approx(1.875 / 2.0, rel=1e-3)  # peak speed 1.875 x mean


def test_trajectory_retarget_early_has_no_jump_and_keeps_limits():
    q0 = READY_POSE_RAD.copy()
    tr = JointTrajectory(q0)
    tr.retarget(0.0, q0 + 0.6, 1.0)
    rng = np.random.default_rng(2)
    t = 0.0
    for k in range(40):  # a new goal every 50 ms, long before the last one is reached
        t_new = t + 0.05
        before = tr.sample(t_new)
        tr.retarget(t_new, q0 + rng.uniform(-0.8, 0.8, 7), t_new + 0.3, v_goal_rad_s=rng.uniform(-0.5, 0.5, 7))
        after = tr.sample(t_new)
        for a, b in zip(before, after):
            assert np.allclose(a, b, atol=1e-9), "position, velocity or acceleration jumped at a re-plan"
        ts = np.linspace(t_new, t_new + 0.05, 11)
        vs = np.array([tr.sample(x)[1] for x in ts])
        acc = np.array([tr.sample(x)[2] for x in ts])
        assert np.all(np.abs(vs) <= JOINT_VELOCITY_LIMIT_RAD_S * 1.001)
        assert np.all(np.abs(acc) <= JOINT_ACCELERATION_LIMIT_RAD_S2 * 1.001)
        t = t_new
    assert tr.stretched_count > 0  # such goals are too fast: segments were stretched to keep the limits


def test_a_stretched_segment_is_the_shortest_on_the_grid_that_keeps_the_limits():
    """The stretch search (vectorised) picks what trying the grid's durations one by one picks: the first
    of T * 1.15^k (k = 0..20) within the limits, with the pass-through velocity if any fits, else without."""
    rng = np.random.default_rng(5)
    zero = np.zeros(7)
    for case in range(60):
        tr = JointTrajectory(READY_POSE_RAD)
        p, v, a = READY_POSE_RAD + rng.normal(0, 0.2, 7), rng.normal(0, 0.5, 7), rng.normal(0, 2.0, 7)
        qg, vg = p + rng.normal(0, 0.4, 7), (rng.normal(0, 0.5, 7) if case % 2 else zero)
        T = 3.0 if case % 3 == 0 else 0.05 + 0.3 * rng.random()  # a third slow enough to fit as asked
        seg = tr._plan_limited(0.0, T, p, v, a, qg, vg)
        vlim, alim = np.maximum(tr.vmax, np.abs(v) * 1.001), np.maximum(tr.amax, np.abs(a) * 1.001)
        want = None
        for v_end in ((vg, zero) if np.any(vg) else (zero,)):
            for k in range(21):
                s = QuinticSegment.plan(0.0, T * 1.15 ** k, p, v, a, qg, v_end, zero)
                vpk, apk = s.peaks()
                if max(np.max(vpk / vlim), np.max(apk / alim)) <= 1.0:
                    want = s
                    break
            if want is not None:
                break
        if want is None:  # nothing fits: the duration with the smallest excess
            continue
        assert seg.duration_s == pytest.approx(want.duration_s, rel=1e-12), case
        np.testing.assert_allclose(seg.coeffs, want.coeffs, rtol=1e-9, atol=1e-12)
        vpk, apk = seg.peaks()
        assert np.all(vpk <= vlim * (1 + 1e-9)) and np.all(apk <= alim * (1 + 1e-9))


def test_a_stream_that_ends_moving_leaves_the_arm_at_rest_on_its_last_goal():
    q0 = READY_POSE_RAD.copy()
    tr = JointTrajectory(q0)
    tr.retarget(0.0, q0 + 0.2, 0.5, v_goal_rad_s=np.full(7, 0.8))  # passes the goal moving, then nothing
    assert np.any(np.abs(tr.sample(0.5)[1]) > 0.5)
    p_end, v_end, a_end = tr.sample(5.0)
    assert np.allclose(p_end, q0 + 0.2, atol=1e-9), f"the arm came to rest {p_end - q0 - 0.2} rad off its last goal"
    assert np.allclose(v_end, 0.0) and np.allclose(a_end, 0.0)
    over = max(float(np.max(np.abs(tr.sample(t)[0] - (q0 + 0.2)))) for t in np.linspace(0.5, 1.5, 101))
    assert over < 0.1, f"braking carried the arm {over:.3f} rad past its goal"
