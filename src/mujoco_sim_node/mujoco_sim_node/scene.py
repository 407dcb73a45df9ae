"""The MuJoCo scene, built in code (MjSpec) around example-robot-data's Panda URDF.

What it holds:

- the Panda from ``panda_collision.urdf`` with static bodies kept (``fusestatic = False``, so
  ``panda_link0``, ``panda_link8``, ``panda_hand`` and ``panda_hand_tcp`` exist, as in Pinocchio); its
  primitive collision shapes collide with the table, floor and object but not with each other, and each
  link is drawn with its STL mesh;
- joint properties and position servos of MuJoCo Menagerie's Panda (kp 4500/4500/3500/3500/2000/2000/2000
  N m/rad, kv 450/450/350/350/200/200/200 N m s/rad, armature 0.1, damping 1, torque limits 87/12 N m),
  with gravity compensation counted against the actuators' torque limits (as the robot's controller does);
- the gripper: the two finger joints coupled by an equality, one servo on their mean opening (0..0.04 m
  per finger, 100 N/m, 10 N s/m), and friction pads on the fingertips;
- a floor, a table whose top lies just under the workspace box, the grasp object on it, two lights;
- a camera ``workspace`` that frames the box, and mocap markers ``target_marker`` (green: the current
  target) and ``true_marker`` (blue: the recorded hand), which do not collide.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from .robot import (ARM_ARMATURE, ARM_DAMPING, ARM_JOINTS, ARM_KP, ARM_KV, EE_FRAME, FINGER_JOINTS,
                    FINGER_OPENING_MAX_M, GRIPPER_FORCE_LIMIT_N, GRIPPER_KP, GRIPPER_KV,
                    JOINT_LOWER_RAD, JOINT_TORQUE_LIMIT_NM, JOINT_UPPER_RAD, READY_POSE_RAD,
                    panda_mesh_dir, panda_urdf_path)
from .workspace import DEFAULT_BOX_MAX_M, DEFAULT_BOX_MIN_M

#: Contact bits: the arm touches the world (floor, table, object) but not itself.
_ARM_CONTYPE, _ARM_CONAFFINITY = 2, 1
_WORLD_CONTYPE, _WORLD_CONAFFINITY = 1, 3
#: The grasp point lies this far below the object's top, m.
GRASP_BELOW_TOP_M = 0.015
#: Extra command range beyond the joint limits, rad: room for the velocity feed-forward term.
CTRL_MARGIN_RAD = 0.3


@dataclass
class SceneConfig:
    """What the scene is built from.

    Attributes
    ----------
    timestep_s : float
        Physics step, s (1 ms or finer).
    box_min_m, box_max_m : sequence of 3 float
        The workspace box in ``panda_link0`` (m): the table and camera are placed around it.
    object_position_m : sequence of 3 float or None
        The grasp point on the object (m): where the tool centre point is when the hand holds it, 1.5 cm
        below the object's top (the fingers are 5 cm long); default the box's centre in x and y, at the
        box's lowest z. The table's top is put under the object.
    object_half_size_m : sequence of 3 float
        Half extents of the box-shaped object, m.
    object_mass_kg : float
    camera_position_m, camera_lookat_m : sequence of 3 float or None
        The ``workspace`` camera; defaults frame the box from the front right.
    camera_fovy_deg : float
    gravity_compensation : bool
        Compensate the arm's weight (as the Panda's controller does), within its torque limits.
    max_render_width, max_render_height : int
        Largest offscreen frame, pixels.
    shadows : bool
        Cast shadows (software rendering without a GPU gets about 4x slower with them).
    """

    timestep_s: float = 0.001
    box_min_m: tuple = DEFAULT_BOX_MIN_M
    box_max_m: tuple = DEFAULT_BOX_MAX_M
    object_position_m: tuple | None = None
    object_half_size_m: tuple = (0.025, 0.025, 0.04)
    object_mass_kg: float = 0.33
    camera_position_m: tuple | None = None
    camera_lookat_m: tuple | None = None
    camera_fovy_deg: float = 45.0
    gravity_compensation: bool = True
    max_render_width: int = 1280
    max_render_height: int = 960
    shadows: bool = False

    def validate(self) -> "SceneConfig":
        if not (np.isfinite(self.timestep_s) and 0 < self.timestep_s <= 0.001):
            raise ValueError(f"timestep_s must be in (0, 0.001] s (1 kHz or finer), got {self.timestep_s}")
        for name in ("box_min_m", "box_max_m", "object_half_size_m"):
            v = np.asarray(getattr(self, name), float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"SceneConfig.{name} must be 3 finite numbers (m), got {getattr(self, name)!r}")
        if np.any(np.asarray(self.object_half_size_m) <= 0) or self.object_mass_kg <= 0:
            raise ValueError("object_half_size_m and object_mass_kg must be positive")
        return self


@dataclass
class PandaScene:
    """A compiled scene and the indices the simulator needs."""

    model: mujoco.MjModel
    config: SceneConfig
    arm_qpos_adr: np.ndarray
    arm_dof_adr: np.ndarray
    finger_qpos_adr: np.ndarray
    finger_dof_adr: np.ndarray
    arm_actuator_ids: np.ndarray
    gripper_actuator_id: int
    ee_body_id: int
    hand_body_id: int
    object_body_id: int
    object_qpos_adr: int
    target_mocap_id: int
    true_mocap_id: int
    camera_name: str = "workspace"
    object_home_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def grasp_offset_m(self) -> np.ndarray:
        """The grasp point (where the tool centre point is when the hand holds the object) relative to the
        object's centre, m."""
        return np.array([0.0, 0.0, float(self.config.object_half_size_m[2]) - GRASP_BELOW_TOP_M])

    def reset(self, data: mujoco.MjData, q_arm_rad=READY_POSE_RAD, finger_opening_m: float = FINGER_OPENING_MAX_M):
        """Put the arm at ``q_arm_rad`` at rest, the gripper open and the object on the table."""
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.arm_qpos_adr] = q_arm_rad
        data.qpos[self.finger_qpos_adr] = finger_opening_m
        a = self.object_qpos_adr
        data.qpos[a:a + 3] = self.object_home_m
        data.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
        data.ctrl[self.arm_actuator_ids] = q_arm_rad
        data.ctrl[self.gripper_actuator_id] = finger_opening_m
        mujoco.mj_forward(self.model, data)


def _look_at_quat(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Quaternion of a MuJoCo camera at ``pos`` looking at ``target`` (camera looks along its -z)."""
    pos, target, up = (np.asarray(v, float) for v in (pos, target, up))
    fwd = target - pos
    fwd /= np.linalg.norm(fwd)
    x = np.cross(fwd, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    R = np.column_stack([x, y, -fwd])
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R.ravel())
    return q


_PANDA_MESHES = ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "finger")


@dataclass
class ObjectPlacement:
    """Where the world's parts go (m, ``panda_link0`` frame).

    Attributes
    ----------
    box_min_m, box_max_m, box_centre_m : (3,) the workspace box and its centre
    object_half_size_m : (3,) half extents of the object
    object_home_m : (3,) the object's centre resting on the table
    table_top_m : float, height of the table's top
    """

    box_min_m: np.ndarray
    box_max_m: np.ndarray
    box_centre_m: np.ndarray
    object_half_size_m: np.ndarray
    object_home_m: np.ndarray
    table_top_m: float


def _set_options(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    """Compiler, physics and rendering options of the scene."""
    spec.modelname = "panda_bci_scene"
    spec.compiler.fusestatic = False  # keep panda_link0/link8/hand/hand_tcp, as in Pinocchio
    spec.compiler.discardvisual = False  # keep the drawn-only geoms added below (meshes, markers)
    spec.option.timestep = float(cfg.timestep_s)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0  # firmer frictional grasps
    spec.visual.global_.offwidth = int(cfg.max_render_width)
    spec.visual.global_.offheight = int(cfg.max_render_height)
    spec.visual.quality.shadowsize = 2048
    spec.visual.headlight.ambient = (0.35, 0.35, 0.35)
    spec.visual.headlight.diffuse = (0.4, 0.4, 0.4)


def _add_materials(spec: mujoco.MjSpec) -> None:
    """The robot's, floor's, table's and object's materials."""
    spec.add_material(name="panda_white", rgba=(0.92, 0.93, 0.94, 1.0), specular=0.4, shininess=0.3)
    spec.add_material(name="panda_dark", rgba=(0.22, 0.22, 0.24, 1.0), specular=0.3, shininess=0.3)
    spec.add_texture(name="floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=(0.32, 0.35, 0.40),
                     rgb2=(0.26, 0.29, 0.33), width=256, height=256)
    floor_mat = spec.add_material(name="floor_mat", texrepeat=(8, 8), reflectance=0.0)
    floor_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    spec.add_material(name="table_mat", rgba=(0.55, 0.42, 0.30, 1.0), specular=0.1)
    spec.add_material(name="object_mat", rgba=(0.95, 0.55, 0.10, 1.0), specular=0.3)


def _set_joint_properties(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    """Menagerie's armature and damping, torque limits and gravity compensation of the joints."""
    arm = set(ARM_JOINTS)
    for j in spec.joints:
        if j.name in arm:
            i = ARM_JOINTS.index(j.name)
            j.armature = ARM_ARMATURE
            j.damping = (ARM_DAMPING, 0.0, 0.0)
            j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.actfrcrange = (-JOINT_TORQUE_LIMIT_NM[i], JOINT_TORQUE_LIMIT_NM[i])
            j.actgravcomp = bool(cfg.gravity_compensation)
        elif j.name in FINGER_JOINTS:
            j.armature = 0.1
            j.damping = (1.0, 0.0, 0.0)
            j.actgravcomp = bool(cfg.gravity_compensation)


def _dress_links(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    """The links' contacts (the URDF's primitives, not drawn), their drawn meshes, the fingertip
    pads and the tool centre point's site."""
    mesh_dir = panda_mesh_dir()
    for name in _PANDA_MESHES:
        spec.add_mesh(name=f"{name}_mesh", file=str(mesh_dir / f"{name}.stl"))
    for body in spec.bodies:
        if not body.name.startswith("panda_"):
            continue
        if cfg.gravity_compensation:
            body.gravcomp = 1.0
        for g in body.geoms:  # the URDF's primitives: contact only, not drawn
            g.group = 3
            g.contype, g.conaffinity = _ARM_CONTYPE, _ARM_CONAFFINITY
            g.rgba = (0.6, 0.6, 0.6, 0.3)
        short = body.name[len("panda_"):]
        mesh = {"leftfinger": "finger", "rightfinger": "finger"}.get(short, short)
        if mesh in _PANDA_MESHES:
            vis = body.add_geom(name=f"{short}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{mesh}_mesh",
                                contype=0, conaffinity=0, group=2, density=0.0,
                                material="panda_dark" if mesh in ("finger", "link7") else "panda_white")
            if short == "rightfinger":
                vis.quat = (0.0, 0.0, 0.0, 1.0)
        if short in ("leftfinger", "rightfinger"):  # fingertip pads (the URDF has only the screw mounts)
            sgn = 1.0 if short == "leftfinger" else -1.0
            body.add_geom(name=f"{short}_pad", type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.009, 0.004, 0.011),
                          pos=(0.0, sgn * 0.0065, 0.044), contype=_ARM_CONTYPE, conaffinity=_ARM_CONAFFINITY,
                          friction=(1.5, 0.01, 0.001), condim=4, solref=(0.004, 1.0), group=3,
                          rgba=(0.1, 0.1, 0.1, 1.0), density=0.0, priority=1)
    tcp = spec.body(EE_FRAME)
    tcp.add_site(name="ee_site", size=(0.006, 0.0, 0.0), group=4, rgba=(1, 0.2, 0.2, 1))


def _couple_fingers(spec: mujoco.MjSpec) -> None:
    """The gripper's fingers coupled by an equality, with a tendon on their mean opening."""
    split = spec.add_tendon(name="finger_split")
    for jn in FINGER_JOINTS:
        split.wrap_joint(jn, 0.5)
    eq = spec.add_equality(name="finger_mimic", type=mujoco.mjtEq.mjEQ_JOINT, name1=FINGER_JOINTS[0],
                           name2=FINGER_JOINTS[1])
    eq.data[:5] = (0.0, 1.0, 0.0, 0.0, 0.0)
    eq.solimp[:3] = (0.95, 0.99, 0.001)
    eq.solref[:2] = (0.005, 1.0)


def _add_actuators(spec: mujoco.MjSpec) -> None:
    """Position servos of the seven arm joints and the gripper's one, with their limits."""
    for i, jn in enumerate(ARM_JOINTS):
        act = spec.add_actuator(name=f"actuator{i + 1}", target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=float(ARM_KP[i]), kv=float(ARM_KV[i]))
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = (JOINT_LOWER_RAD[i] - CTRL_MARGIN_RAD, JOINT_UPPER_RAD[i] + CTRL_MARGIN_RAD)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = (-JOINT_TORQUE_LIMIT_NM[i], JOINT_TORQUE_LIMIT_NM[i])
    g_act = spec.add_actuator(name="gripper", target="finger_split", trntype=mujoco.mjtTrn.mjTRN_TENDON)
    g_act.set_to_position(kp=GRIPPER_KP, kv=GRIPPER_KV)
    g_act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    g_act.ctrlrange = (0.0, FINGER_OPENING_MAX_M)
    g_act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    g_act.forcerange = (-GRIPPER_FORCE_LIMIT_N, GRIPPER_FORCE_LIMIT_N)


def place_object(cfg: SceneConfig) -> ObjectPlacement:
    """The object's home and the table's height: the grasp point at ``cfg.object_position_m`` (default
    the box's centre in x and y at its lowest z), the table's top under the object."""
    box_min, box_max = np.asarray(cfg.box_min_m, float), np.asarray(cfg.box_max_m, float)
    centre = 0.5 * (box_min + box_max)
    half = np.asarray(cfg.object_half_size_m, float)
    if cfg.object_position_m is None:
        obj = np.array([centre[0], centre[1], box_min[2]])
    else:
        obj = np.asarray(cfg.object_position_m, float).reshape(3)
    obj[2] -= half[2] - GRASP_BELOW_TOP_M  # object centre from the grasp point
    table_top = max(float(obj[2] - half[2]), 0.01)
    obj[2] = table_top + half[2]
    return ObjectPlacement(box_min, box_max, centre, half, obj, table_top)


def _add_floor_table_object(spec: mujoco.MjSpec, cfg: SceneConfig, place: ObjectPlacement) -> None:
    """The floor, the table around the box and under the object, and the free object on it."""
    box_min, box_max, obj, table_top = place.box_min_m, place.box_max_m, place.object_home_m, place.table_top_m
    wb = spec.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(0.0, 0.0, 0.05), material="floor_mat",
                contype=_WORLD_CONTYPE, conaffinity=_WORLD_CONAFFINITY, group=0)
    t_lo = np.array([max(0.18, box_min[0] - 0.12), min(box_min[1], obj[1]) - 0.15])
    t_hi = np.array([box_max[0] + 0.15, max(box_max[1], obj[1]) + 0.15])
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, material="table_mat", group=0,
                size=(0.5 * (t_hi[0] - t_lo[0]), 0.5 * (t_hi[1] - t_lo[1]), 0.5 * table_top),
                pos=(0.5 * (t_lo[0] + t_hi[0]), 0.5 * (t_lo[1] + t_hi[1]), 0.5 * table_top),
                contype=_WORLD_CONTYPE, conaffinity=_WORLD_CONAFFINITY, friction=(0.8, 0.005, 0.0001))
    ob = wb.add_body(name="grasp_object", pos=tuple(obj))
    ob.add_freejoint(name="grasp_object_free")
    ob.add_geom(name="grasp_object_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=tuple(place.object_half_size_m),
                material="object_mat", mass=float(cfg.object_mass_kg), contype=_WORLD_CONTYPE,
                conaffinity=_WORLD_CONAFFINITY, friction=(1.2, 0.01, 0.001), condim=4, group=0)


def _add_lights_camera_markers(spec: mujoco.MjSpec, cfg: SceneConfig, centre: np.ndarray) -> None:
    """Two lights, the ``workspace`` camera framing the box (centre ``centre``) and the two markers."""
    wb = spec.worldbody
    wb.add_light(name="key", pos=(centre[0] + 0.3, centre[1] - 1.2, 2.2), dir=(-0.15, 0.45, -1.0),
                 type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=bool(cfg.shadows), diffuse=(0.7, 0.7, 0.7),
                 specular=(0.2, 0.2, 0.2))
    wb.add_light(name="fill", pos=(centre[0], centre[1] + 1.0, 1.8), dir=(0.0, -0.5, -1.0),
                 castshadow=False, diffuse=(0.3, 0.3, 0.3))
    cam_pos = np.asarray(cfg.camera_position_m if cfg.camera_position_m is not None
                         else (centre[0] + 0.7, centre[1] - 0.75, centre[2] + 0.4), float)
    cam_look = np.asarray(cfg.camera_lookat_m if cfg.camera_lookat_m is not None
                          else (centre[0] - 0.1, centre[1], centre[2]), float)
    wb.add_camera(name="workspace", pos=tuple(cam_pos), quat=tuple(_look_at_quat(cam_pos, cam_look)),
                  fovy=float(cfg.camera_fovy_deg))
    for name, rgba in (("target_marker", (0.1, 0.85, 0.25, 0.75)), ("true_marker", (0.2, 0.45, 1.0, 0.75))):
        mk = wb.add_body(name=name, mocap=True, pos=tuple(centre))
        mk.add_geom(name=f"{name}_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=(0.014, 0, 0), rgba=rgba,
                    contype=0, conaffinity=0, group=1, density=0.0)


def build_spec(config: SceneConfig | None = None) -> tuple[mujoco.MjSpec, np.ndarray]:
    """The scene as an MjSpec (before compiling) and the object's home position (m).

    Built in stages, in this order (the order of the spec's elements): options, materials, the
    robot's joints and links, the gripper's coupling, the actuators, then the world.
    """
    cfg = (config or SceneConfig()).validate()
    spec = mujoco.MjSpec.from_file(str(panda_urdf_path()))
    _set_options(spec, cfg)
    _add_materials(spec)
    _set_joint_properties(spec, cfg)
    _dress_links(spec, cfg)
    _couple_fingers(spec)
    _add_actuators(spec)
    place = place_object(cfg)
    _add_floor_table_object(spec, cfg, place)
    _add_lights_camera_markers(spec, cfg, place.box_centre_m)
    return spec, place.object_home_m


def build_scene(config: SceneConfig | None = None) -> PandaScene:
    """Compile the scene; see the module docstring.

    Parameters
    ----------
    config : SceneConfig, optional

    Returns
    -------
    PandaScene
    """
    cfg = (config or SceneConfig()).validate()
    spec, obj = build_spec(cfg)
    model = spec.compile()
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINTS]
    fid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in FINGER_JOINTS]
    aid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"actuator{i + 1}") for i in range(7)]
    body = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    obj_body = body("grasp_object")
    free = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "grasp_object_free")
    return PandaScene(
        model=model, config=cfg,
        arm_qpos_adr=np.array([model.jnt_qposadr[j] for j in jid]),
        arm_dof_adr=np.array([model.jnt_dofadr[j] for j in jid]),
        finger_qpos_adr=np.array([model.jnt_qposadr[j] for j in fid]),
        finger_dof_adr=np.array([model.jnt_dofadr[j] for j in fid]),
        arm_actuator_ids=np.array(aid),
        gripper_actuator_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper"),
        ee_body_id=body(EE_FRAME), hand_body_id=body("panda_hand"), object_body_id=obj_body,
        object_qpos_adr=int(model.jnt_qposadr[free]),
        target_mocap_id=int(model.body_mocapid[body("target_marker")]),
        true_mocap_id=int(model.body_mocapid[body("true_marker")]),
        object_home_m=obj.copy())
