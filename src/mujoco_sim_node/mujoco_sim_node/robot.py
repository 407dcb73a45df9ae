"""The Franka Panda as the project uses it: where its model lies, its joints, limits and gains.

One URDF (example-robot-data's ``panda_collision.urdf``) is read by both Pinocchio (inverse kinematics)
and MuJoCo (simulation), so the two share one kinematic model. The limits below are Franka's published
ones (they match the URDF); the actuator gains are those of MuJoCo Menagerie's ``franka_emika_panda``
model (a position servo ``kp (q_cmd - q) - kv qdot`` per joint, with the arm's joints' armature 0.1 and
damping 1).
"""
from __future__ import annotations

import os
import site
import sys
from pathlib import Path

import numpy as np

#: Arm joints, in kinematic order.
ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Gripper joints (prismatic, 0..0.04 m each, the second mimics the first).
FINGER_JOINTS: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")
#: The frame the arm is controlled in (REP-103 base frame of the robot).
BASE_FRAME = "panda_link0"
#: The end effector: the tool centre point between the fingertips (URDF link ``panda_hand_tcp``).
EE_FRAME = "panda_hand_tcp"

#: Joint position limits, rad (Franka's datasheet, as in the URDF).
JOINT_LOWER_RAD = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
JOINT_UPPER_RAD = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
#: Joint velocity limits, rad/s.
JOINT_VELOCITY_LIMIT_RAD_S = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
#: Joint acceleration limits, rad/s^2 (Franka's datasheet).
JOINT_ACCELERATION_LIMIT_RAD_S2 = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: Joint torque limits, N m.
JOINT_TORQUE_LIMIT_NM = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: The ready pose, rad: hand pointing down in front of the robot.
READY_POSE_RAD = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])

#: Position-servo gains of MuJoCo Menagerie's Panda: stiffness kp (N m/rad) and damping kv (N m s/rad).
ARM_KP = np.array([4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0])
ARM_KV = np.array([450.0, 450.0, 350.0, 350.0, 200.0, 200.0, 200.0])
#: Joint armature (kg m^2) and viscous damping (N m s/rad) of Menagerie's Panda.
ARM_ARMATURE = 0.1
ARM_DAMPING = 1.0
#: Gripper: opening per finger, m, and the servo on the fingers' mean opening. Menagerie's 100 N/m
#: squeezes a 5 cm object with about 2.5 N, which lets a 0.33 kg object slip; 800 N/m gives about 20 N,
#: within the Franka Hand's 70 N continuous force.
FINGER_OPENING_MAX_M = 0.04
GRIPPER_KP = 800.0
GRIPPER_KV = 40.0
GRIPPER_FORCE_LIMIT_N = 70.0


def example_robot_data_dir() -> Path:
    """The ``robots/`` folder of the installed example-robot-data package.

    Returns
    -------
    pathlib.Path
        ``.../cmeel.prefix/share/example-robot-data/robots``.

    Raises
    ------
    FileNotFoundError
        When example-robot-data is not installed in this Python environment.
    """
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    candidates = [Path(env)] if env else []
    roots = list(site.getsitepackages()) + [site.getusersitepackages()] + list(sys.path)
    for root in roots:
        candidates.append(Path(root) / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    for c in candidates:
        if (c / "panda_description").is_dir():
            return c
    raise FileNotFoundError("example-robot-data's robots/panda_description was not found under "
                            f"{[str(c) for c in candidates[:4]]}...; install it with "
                            "`pip install example-robot-data` or set EXAMPLE_ROBOT_DATA_DIR")


def panda_urdf_path() -> Path:
    """Path of ``panda_description/urdf/panda_collision.urdf`` (STL collision meshes, primitives)."""
    p = example_robot_data_dir() / "panda_description" / "urdf" / "panda_collision.urdf"
    if not p.is_file():
        raise FileNotFoundError(f"{p} does not exist: example-robot-data is incomplete")
    return p


def panda_mesh_dir() -> Path:
    """Folder of the Panda's STL link meshes (used as the rendered shape of each link)."""
    return example_robot_data_dir() / "panda_description" / "meshes" / "collision"

#: The posture the simulator's IK pulls toward: the ready pose with the hand turned 90 degrees
#: (joint 7 at -pi/4), so the fingers close along the base's x axis, across a reach that the workspace
#: map lays along the base's y axis (see workspace.py); at the ready pose they close along y.
GRASP_POSTURE_RAD = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, -np.pi / 4])
