"""The robot's own touch: what the simulated gripper feels of the object (no ROS).

:class:`RobotTouch` reads MuJoCo's contacts between the fingers (each finger body's geoms: the URDF's
primitives and the fingertip pad) and the grasp object, and gives the same three quantities as the
participant's recorded grasp sensors (``/sensors/grasp``), in the same units:

- ``grip_force_n``: the mean over the two fingers of each finger's summed contact normal force on the
  object, N (the recorded GF is the mean normal force of the two contact plates);
- ``load_force_n``: the vertical (world z, up positive) component of the fingers' summed contact force on
  the object, N: the object's weight carried by the fingers while it is held (the recorded LF is the
  summed tangential force of the two plates);
- ``object_height_m``: the object's height above its home on the table, m (the recorded stream gives the
  object sensor's height, and the copilot's state machine learns the table's level from it at rest; here
  the table is 0).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .robot import FINGER_JOINTS
from .scene import PandaScene

#: Channels of the robot's touch, in order (as /sensors/grasp names them): N, N, m.
TOUCH_CHANNELS = ("grip_force_n", "load_force_n", "object_height_m")


@dataclass
class TouchSample:
    """One reading of the robot's touch.

    Attributes
    ----------
    grip_force_n, load_force_n, object_height_m : float
        See the module docstring (N, N, m).
    left_contact_n, right_contact_n : float
        Each finger's summed normal force on the object, N (0 without contact).
    """

    grip_force_n: float
    load_force_n: float
    object_height_m: float
    left_contact_n: float
    right_contact_n: float

    @property
    def both_fingers(self) -> bool:
        """Both fingers touch the object."""
        return self.left_contact_n > 0.0 and self.right_contact_n > 0.0

    def channels(self) -> tuple[float, float, float]:
        """The values in :data:`TOUCH_CHANNELS` order."""
        return (self.grip_force_n, self.load_force_n, self.object_height_m)


class RobotTouch:
    """Reads the fingers' contacts with the object from a simulation's ``MjData``.

    Parameters
    ----------
    scene : PandaScene
        The compiled scene (finger bodies and the object are found by name).
    """

    def __init__(self, scene: PandaScene):
        m = scene.model
        self.model = m
        self.scene = scene
        fingers = []
        for jn in FINGER_JOINTS:  # the body each finger joint moves
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
            fingers.append(int(m.jnt_bodyid[jid]))
        self.finger_body_ids = tuple(fingers)
        self.object_body_id = int(scene.object_body_id)
        self.home_z_m = float(scene.object_home_m[2])
        self._f6 = np.zeros(6)

    def read(self, data: mujoco.MjData) -> TouchSample:
        """The touch now (after a step or ``mj_forward``).

        Returns
        -------
        TouchSample
        """
        m, obj = self.model, self.object_body_id
        normal = [0.0, 0.0]
        up_n = 0.0
        gb = m.geom_bodyid
        for i in range(data.ncon):
            c = data.contact[i]
            b1, b2 = int(gb[c.geom1]), int(gb[c.geom2])
            if obj not in (b1, b2):
                continue
            other = b2 if b1 == obj else b1
            if other not in self.finger_body_ids:
                continue
            mujoco.mj_contactForce(m, data, i, self._f6)
            frame = c.frame.reshape(3, 3)
            world = frame.T @ self._f6[:3]  # on geom2, pushed away from geom1
            on_object = world if b2 == obj else -world
            normal[self.finger_body_ids.index(other)] += float(self._f6[0])
            up_n += float(on_object[2])
        height = float(data.xpos[obj][2]) - self.home_z_m
        return TouchSample(grip_force_n=0.5 * (normal[0] + normal[1]), load_force_n=up_n, object_height_m=height,
                           left_contact_n=normal[0], right_contact_n=normal[1])
