"""What the live view derives from the graph's topics for Foxglove's panels (ROS-free).

The live view (``bci_tools.live_view_node``) forwards every topic of the graph as it is (the CDR bytes
with the ``ros2msg`` schema, ``bci_tools.mcap_schema``) and adds what a display needs and the graph does
not publish:

* the Panda's frames, from ``/joint_states`` through the URDF's kinematic chain
  (:class:`RobotFrames`, Pinocchio), as ``foxglove.FrameTransforms`` on ``/tf``;
* the scene (object, current target, decoded and recorded hand) in ``panda_link0``, mapped from the
  dataset's frame by the simulator's workspace map, as ``foxglove.SceneUpdate`` (:func:`scene_update`);
* a few EEG channels for a plot (:func:`eeg_plot_values`) and the recorded index-thumb midpoint
  (:func:`recorded_midpoint_m`).

:class:`RateLimiter` thins a derived stream to what a display needs.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from bci_data.kinematics import midpoint

__all__ = ["RateLimiter", "RobotFrames", "LinkPose", "eeg_plot_values", "recorded_midpoint_m",
           "scene_update", "frame_transforms", "SceneState", "MIDPOINT_CHANNELS"]

#: kinematic channels of the index (sensor 2) and thumb (sensor 3) positions, m
MIDPOINT_CHANNELS = ("Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3")


class RateLimiter:
    """Lets a message through at most ``max_rate_hz`` times a second (0 or less: every message).

    Parameters
    ----------
    max_rate_hz : float
        Hz.
    """

    def __init__(self, max_rate_hz: float):
        self.period_s = 1.0 / float(max_rate_hz) if max_rate_hz and max_rate_hz > 0 else 0.0
        self._next_s = -np.inf

    def due(self, now_s: float) -> bool:
        """True when a message at ``now_s`` (s, monotonic) goes out; then the next waits one period."""
        if now_s < self._next_s:
            return False
        # the slots keep their cadence (a message a little after its slot does not push the next one back),
        # and start again from now after a pause longer than a period
        late_s = now_s - self._next_s
        self._next_s = (self._next_s if late_s < self.period_s else now_s) + self.period_s
        return True


@dataclass(frozen=True)
class LinkPose:
    """A link's pose in the root link's frame: translation (m) and rotation (quaternion x, y, z, w)."""

    link: str
    translation_m: tuple
    rotation_xyzw: tuple


class RobotFrames:
    """Each link's pose from joint positions, by the URDF's kinematic chain (Pinocchio).

    Parameters
    ----------
    urdf_path : path
        The robot's URDF (the simulator's: example-robot-data's ``panda_collision.urdf``).
    """

    def __init__(self, urdf_path):
        import pinocchio as pin

        self._pin = pin
        self.urdf_path = Path(urdf_path)
        self.model = pin.buildModelFromUrdf(str(self.urdf_path))
        self.data = self.model.createData()
        self.root_link = next(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)
        self.links = [(i, f.name) for i, f in enumerate(self.model.frames)
                      if f.type == pin.FrameType.BODY and f.name != self.root_link]
        self._q_index = {self.model.names[j]: self.model.joints[j].idx_q for j in range(1, self.model.njoints)}
        self.q = pin.neutral(self.model)

    def link_poses(self, joint_names: Sequence[str], positions: Sequence[float]) -> list[LinkPose]:
        """The pose of every link in the root link's frame, at the given joint positions (rad or m).

        Joints not named keep their last position (at first the neutral one); names the URDF lacks are
        ignored.
        """
        for name, value in zip(joint_names, positions):
            k = self._q_index.get(name)
            if k is not None and np.isfinite(value):
                self.q[k] = float(value)
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, self.q)
        pin.updateFramePlacements(self.model, self.data)
        out = []
        for i, name in self.links:
            placement = self.data.oMf[i]
            quat = pin.Quaternion(placement.rotation)
            out.append(LinkPose(name, tuple(float(v) for v in placement.translation),
                                (float(quat.x), float(quat.y), float(quat.z), float(quat.w))))
        return out


def frame_transforms(root_link: str, poses: Sequence[LinkPose], stamp_ns: int):
    """``foxglove.FrameTransforms`` of ``poses``, each link's frame under ``root_link``."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3

    ts = _timestamp(stamp_ns)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=ts, parent_frame_id=root_link, child_frame_id=p.link,
                       translation=Vector3(x=p.translation_m[0], y=p.translation_m[1], z=p.translation_m[2]),
                       rotation=Quaternion(x=p.rotation_xyzw[0], y=p.rotation_xyzw[1], z=p.rotation_xyzw[2],
                                           w=p.rotation_xyzw[3]))
        for p in poses])


def eeg_plot_values(data: np.ndarray, channel_names: Sequence[str], wanted: Sequence[str]) -> tuple[list, np.ndarray]:
    """The mean over a chunk (n_samples x channels, uV) of the ``wanted`` channels present, in that order.

    Returns
    -------
    names : list of str
        The wanted channels the chunk has.
    values_uv : ndarray float32 (len(names),)
        Their means over the chunk (a 20 ms boxcar at the replay's chunks; NaN samples left out).
    """
    index = {n: k for k, n in enumerate(channel_names)}
    names = [n for n in wanted if n in index]
    cols = [index[n] for n in names]
    data = np.asarray(data, np.float32).reshape(-1, len(channel_names))
    if not cols or data.shape[0] == 0:
        return names, np.zeros(len(names), np.float32)
    with np.errstate(all="ignore"):
        values = np.nanmean(data[:, cols], axis=0) if np.isnan(data[:, cols]).any() else data[:, cols].mean(axis=0)
    return names, values.astype(np.float32)


def recorded_midpoint_m(data: np.ndarray, channel_names: Sequence[str]) -> np.ndarray | None:
    """The index-thumb midpoint (m, the dataset's frame) of a kinematics chunk's last sample; None when
    the chunk lacks Px2..Pz3 or is empty."""
    index = {n: k for k, n in enumerate(channel_names)}
    if any(c not in index for c in MIDPOINT_CHANNELS):
        return None
    data = np.asarray(data, np.float64).reshape(-1, len(channel_names))
    if data.shape[0] == 0:
        return None
    return midpoint(data[-1, [index[c] for c in MIDPOINT_CHANNELS]])


@dataclass
class SceneState:
    """The latest of each marker, in ``panda_link0`` (m); None until known."""

    object_m: np.ndarray | None = None
    object_size_m: tuple = (0.05, 0.05, 0.08)
    target_m: np.ndarray | None = None
    decoded_index_m: np.ndarray | None = None
    decoded_thumb_m: np.ndarray | None = None
    decoded_midpoint_m: np.ndarray | None = None
    recorded_midpoint_m: np.ndarray | None = None


#: marker colours (r, g, b, a)
COLOURS = {"object": (0.85, 0.55, 0.2, 0.9), "target": (0.1, 0.8, 0.2, 0.9), "decoded": (0.2, 0.4, 1.0, 0.9),
           "recorded": (0.9, 0.1, 0.1, 0.9)}


def scene_update(state: SceneState, frame_id: str, stamp_ns: int):
    """``foxglove.SceneUpdate`` with one entity per known marker: the object (a box), the current target
    (a green sphere), the decoded hand (blue: index, thumb and their midpoint) and the recorded midpoint
    (red)."""
    from foxglove.messages import CubePrimitive, SceneEntity, SceneUpdate, SpherePrimitive, Vector3

    ts = _timestamp(stamp_ns)
    entities = []

    def sphere(p, colour, size_m):
        return SpherePrimitive(pose=_pose(p), size=Vector3(x=size_m, y=size_m, z=size_m), color=_colour(colour))

    if state.object_m is not None:
        sx, sy, sz = state.object_size_m
        entities.append(SceneEntity(timestamp=ts, frame_id=frame_id, id="object", cubes=[
            CubePrimitive(pose=_pose(state.object_m), size=Vector3(x=sx, y=sy, z=sz),
                          color=_colour(COLOURS["object"]))]))
    if state.target_m is not None:
        entities.append(SceneEntity(timestamp=ts, frame_id=frame_id, id="target",
                                    spheres=[sphere(state.target_m, COLOURS["target"], 0.03)]))
    decoded = [p for p in (state.decoded_index_m, state.decoded_thumb_m) if p is not None]
    if state.decoded_midpoint_m is not None or decoded:
        spheres = [sphere(p, COLOURS["decoded"], 0.015) for p in decoded]
        if state.decoded_midpoint_m is not None:
            spheres.append(sphere(state.decoded_midpoint_m, COLOURS["decoded"], 0.025))
        entities.append(SceneEntity(timestamp=ts, frame_id=frame_id, id="decoded_hand", spheres=spheres))
    if state.recorded_midpoint_m is not None:
        entities.append(SceneEntity(timestamp=ts, frame_id=frame_id, id="recorded_hand",
                                    spheres=[sphere(state.recorded_midpoint_m, COLOURS["recorded"], 0.025)]))
    return SceneUpdate(entities=entities)


def _pose(p):
    from foxglove.messages import Pose, Quaternion, Vector3

    p = np.asarray(p, float).reshape(3)
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _colour(rgba):
    from foxglove.messages import Color

    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _timestamp(stamp_ns: int):
    from foxglove.messages import Timestamp

    stamp_ns = int(stamp_ns)
    return Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)
