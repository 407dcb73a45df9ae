"""The live view's ROS-free derivations: the Panda's frames by the URDF chain, the display's rate caps,
the EEG plot values and the recorded midpoint."""
from __future__ import annotations

import numpy as np
import pytest

from bci_tools.live_view import RateLimiter, RobotFrames, eeg_plot_values, recorded_midpoint_m


def test_link_frames_follow_the_kinematic_chain_as_the_simulator_computes_it():
    import pinocchio as pin
    from mujoco_sim_node.robot import panda_urdf_path

    frames = RobotFrames(panda_urdf_path())
    q = [0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.7]
    names = [f"panda_joint{k}" for k in range(1, 8)] + ["panda_finger_joint1", "panda_finger_joint2"]
    poses = {p.link: p for p in frames.link_poses(names, q + [0.02, 0.02])}
    assert frames.root_link == "panda_link0" and {"panda_link7", "panda_hand", "panda_leftfinger"} <= set(poses)
    # the hand's tool centre point, independently: Pinocchio's own frame placement
    model = pin.buildModelFromUrdf(str(panda_urdf_path()))
    data = model.createData()
    qq = pin.neutral(model)
    qq[:9] = q + [0.02, 0.02]
    pin.framesForwardKinematics(model, data, qq)
    tcp = data.oMf[model.getFrameId("panda_hand_tcp")]
    np.testing.assert_allclose(poses["panda_hand_tcp"].translation_m, tcp.translation, atol=1e-12)
    x, y, z, w = poses["panda_hand_tcp"].rotation_xyzw
    np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), tcp.rotation, atol=1e-9)
    # the ready pose's TCP is about 0.5 m in front of the base, 0.5 m up
    ready = {p.link: p for p in frames.link_poses(names, [0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])}
    assert ready["panda_hand_tcp"].translation_m[0] == pytest.approx(0.307, abs=0.01)


def test_rate_limiter_caps_a_stream_at_its_rate():
    limit = RateLimiter(30.0)
    t = np.arange(0, 10, 0.01)  # 100 Hz for 10 s
    passed = sum(limit.due(s) for s in t)
    assert 295 <= passed <= 301  # 30 a second
    assert all(RateLimiter(0).due(s) for s in t[:10])


def test_eeg_plot_is_each_channels_chunk_mean_and_the_midpoint_the_last_samples():
    data = np.arange(10 * 4, dtype=np.float32).reshape(10, 4)
    names, values = eeg_plot_values(data, ["Fp1", "C3", "Cz", "C4"], ["C3", "Pz", "C4"])
    assert names == ["C3", "C4"]
    np.testing.assert_allclose(values, [data[:, 1].mean(), data[:, 3].mean()])
    kin = np.zeros((3, 6))
    kin[-1] = [0.1, 0.2, 0.3, 0.3, 0.4, 0.5]
    np.testing.assert_allclose(recorded_midpoint_m(kin, ["Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3"]), [0.2, 0.3, 0.4])
    assert recorded_midpoint_m(kin, ["a", "b", "c", "d", "e", "f"]) is None
