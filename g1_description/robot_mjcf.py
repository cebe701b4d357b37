"""The robot-only MJCF of the G1 exactly as the simulator uses it (pinocchio-loadable).

Built from Menagerie's ``g1.xml`` with :class:`mujoco.MjSpec`:

* pelvis fixed at :data:`PELVIS_POS_WORLD`, identity orientation (the free joint is removed);
* legs **removed** (locomotion is out of scope); the three waist joints **removed**, i.e. the
  torso is welded to the pelvis at waist = 0, as the controller assumes;
* the fixed rubber hands replaced by the 1-DoF pincer gripper of :mod:`g1_description.gripper`
  (hinge joints named :data:`GRIPPER_JOINT`);
* TCP sites named :data:`TCP_SITE` at :data:`TCP_OFFSET_IN_WRIST` in the wrist-yaw bodies;
* the head camera ``head_d435i`` on the torso link (see :data:`HEAD_CAMERA_POS_IN_TORSO`);
* every position servo replaced by a **torque motor** per arm joint (ctrlrange = Menagerie's
  ``actuatorfrcrange``) and per gripper joint (+-GRIPPER_EFFORT_MAX); the simulator computes the
  G1 motor law itself every physics step.

The file is self-contained (absolute ``meshdir``, no ``<include>``), so
``pinocchio.buildModelFromMJCF(str(robot_mjcf_path()))`` loads it. The model then has 16 joints:
the 14 arm joints in :class:`lcm_types.joints.ArmJoint` order per side and the two gripper hinges.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
from pathlib import Path
from typing import Final

import mujoco
import numpy as np

from g1_description import gripper as grip
from lcm_types.joints import ARM_JOINT_NAMES, Arm

__all__ = [
    "HEAD_CAMERA_FOVY_DEG",
    "HEAD_CAMERA_NAME",
    "HEAD_CAMERA_PITCH_DOWN",
    "HEAD_CAMERA_POS_IN_TORSO",
    "build_robot_spec",
    "robot_mjcf_path",
    "robot_mjcf_xml",
]

# Head camera (Intel D435i on the G1 torso link, Unitree URDF): [m] position in the torso-link
# frame, [rad] pitch below the horizontal, [deg] vertical field of view of the colour stream.
HEAD_CAMERA_NAME: Final = "head_d435i"
HEAD_CAMERA_POS_IN_TORSO: Final = np.array([0.058, 0.018, 0.430])
HEAD_CAMERA_PITCH_DOWN: Final = 0.83
HEAD_CAMERA_FOVY_DEG: Final = 58.0

_LEG_ROOTS: Final = ("left_hip_pitch_link", "right_hip_pitch_link")
_WAIST_JOINTS: Final = ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
_RUBBER_HAND_MESH: Final = {Arm.LEFT: "left_rubber_hand", Arm.RIGHT: "right_rubber_hand"}


def _quat_z(angle: float) -> list[float]:
    return [math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0)]


def _add_gripper(spec: mujoco.MjSpec, arm: Arm) -> None:
    from g1_description import GRIPPER_JOINT, TCP_OFFSET_IN_WRIST, TCP_SITE, WRIST_BODY

    s = grip.side_sign(arm)
    wrist = spec.body(WRIST_BODY[arm])
    for geom in list(wrist.geoms):
        if geom.meshname == _RUBBER_HAND_MESH[arm]:
            spec.delete(geom)
    pivot = grip.JAW_PIVOT_IN_WRIST * np.array([1.0, s, 1.0])
    half = [grip.JAW_LENGTH / 2.0, grip.JAW_THICKNESS / 2.0, grip.JAW_HALF_HEIGHT]
    side = "right" if arm == Arm.RIGHT else "left"
    jaw_kw = {"type": mujoco.mjtGeom.mjGEOM_BOX, "size": half, "friction": [1.5, 0.02, 0.002],
              "condim": 4, "rgba": [0.15, 0.15, 0.18, 1.0], "solref": [0.005, 1.0]}
    # Fixed jaw: a frame at the pivot, rotated away from the hand axis by FIXED_JAW_TILT (toward -y
    # for the right hand); the inner face lies on the frame's x axis.
    fixed_angle = -s * grip.FIXED_JAW_TILT
    c, si = math.cos(fixed_angle), math.sin(fixed_angle)
    local = np.array([grip.JAW_LENGTH / 2.0, -s * grip.JAW_THICKNESS / 2.0, 0.0])
    wrist.add_geom(name=f"{side}_fixed_jaw", pos=pivot + np.array([c * local[0] - si * local[1],
                                                                   si * local[0] + c * local[1], 0.0]),
                   quat=_quat_z(fixed_angle), mass=0.04, **jaw_kw)
    # Moving jaw: rotated GRIPPER_Q_MAX further open at q = 0; q closes it onto the fixed jaw.
    jaw_body = wrist.add_body(name=f"{side}_moving_jaw", pos=pivot, quat=_quat_z(fixed_angle + s * grip.GRIPPER_Q_MAX))
    jaw_body.add_joint(name=GRIPPER_JOINT[arm], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, -s],
                       range=[0.0, grip.GRIPPER_Q_MAX], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                       armature=0.001, damping=0.02, frictionloss=0.0)
    jaw_body.add_geom(name=f"{side}_moving_jaw_geom", pos=[grip.JAW_LENGTH / 2.0, s * grip.JAW_THICKNESS / 2.0, 0.0],
                      mass=0.04, **jaw_kw)
    # The moving jaw's pivot sits inside the wrist; its grandparent link is not filtered by default.
    spec.add_exclude(bodyname1=f"{side}_wrist_pitch_link", bodyname2=f"{side}_moving_jaw")
    wrist.add_site(name=TCP_SITE[arm], pos=TCP_OFFSET_IN_WRIST[arm], size=[0.008, 0.008, 0.008],
                   rgba=[1.0, 0.2, 0.2, 1.0], group=5)


def build_robot_spec() -> mujoco.MjSpec:
    """The robot-only :class:`mujoco.MjSpec` described in the module docstring (not yet compiled)."""
    from g1_description import PELVIS_POS_WORLD, menagerie_g1_dir, menagerie_g1_xml

    spec = mujoco.MjSpec.from_file(str(menagerie_g1_xml()))
    spec.modelname = "g1_fixed_pelvis_grippers"
    spec.meshdir = str(menagerie_g1_dir() / "assets")
    for act in list(spec.actuators):
        spec.delete(act)
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    for key in list(spec.keys):
        spec.delete(key)
    spec.delete(spec.joint("floating_base_joint"))
    for name in _LEG_ROOTS:
        spec.delete(spec.body(name))
    for name in _WAIST_JOINTS:
        spec.delete(spec.joint(name))
    for mesh in list(spec.meshes):
        if "hip" in mesh.name or "knee" in mesh.name or "ankle" in mesh.name or "rubber_hand" in mesh.name:
            spec.delete(mesh)
    pelvis = spec.body("pelvis")
    pelvis.pos = np.asarray(PELVIS_POS_WORLD, dtype=float)
    pelvis.quat = [1.0, 0.0, 0.0, 0.0]
    for arm in Arm:
        _add_gripper(spec, arm)
    p = HEAD_CAMERA_PITCH_DOWN
    spec.body("torso_link").add_camera(
        name=HEAD_CAMERA_NAME, pos=HEAD_CAMERA_POS_IN_TORSO, fovy=HEAD_CAMERA_FOVY_DEG,
        quat=_camera_quat(p))
    for name in ARM_JOINT_NAMES:
        lo, hi = spec.joint(name).actfrcrange
        spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrlrange=[lo, hi], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE)
    from g1_description import GRIPPER_JOINT

    for arm in Arm:
        spec.add_actuator(name=GRIPPER_JOINT[arm], target=GRIPPER_JOINT[arm], trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrlrange=[-grip.GRIPPER_EFFORT_MAX, grip.GRIPPER_EFFORT_MAX],
                          ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE)
    return spec


def _camera_quat(pitch_down: float) -> list[float]:
    """Quaternion (w, x, y, z) of a MuJoCo camera (-z forward, +y up) looking along +x, pitched down."""
    x_axis = np.array([0.0, -1.0, 0.0])
    y_axis = np.array([math.sin(pitch_down), 0.0, math.cos(pitch_down)])
    z_axis = np.cross(x_axis, y_axis)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x_axis, y_axis, z_axis]).ravel())
    return quat.tolist()


def robot_mjcf_xml() -> str:
    """The robot-only MJCF text (see :func:`robot_mjcf_path`).

    The pelvis is wrapped in a massless, joint-less ``g1_anchor`` body at the world origin:
    pinocchio's MJCF parser ignores the placement of a top-level body, and this keeps pinocchio's
    world frame equal to MuJoCo's (pelvis at PELVIS_POS_WORLD in both).
    """
    xml = build_robot_spec().to_xml()
    xml, n_open = re.subn(r'(<body name="pelvis"[^>]*>)', r'<body name="g1_anchor">\n      \1', xml, count=1)
    head, sep, tail = xml.rpartition("</worldbody>")
    if n_open != 1 or not sep:
        raise RuntimeError("unexpected MJCF layout from MjSpec.to_xml(): cannot anchor the pelvis")
    return head + "  </body>\n  " + sep + tail


def _build_dir() -> Path:
    env = os.environ.get("HVLM_BUILD_DIR")
    if env:
        return Path(env) / "g1"
    return Path(__file__).resolve().parents[1] / "build" / "g1"


@functools.lru_cache(maxsize=1)
def robot_mjcf_path() -> Path:
    """Write (once per content) and return the robot-only MJCF; see the module docstring.

    The file is ``build/g1/g1_fixed_<hash>.xml`` under the repository (``$HVLM_BUILD_DIR/g1`` when
    set); its name changes whenever its content does, so a stale cache is never read.
    """
    xml = robot_mjcf_xml()
    digest = hashlib.sha256(xml.encode()).hexdigest()[:12]
    folder = _build_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"g1_fixed_{digest}.xml"
    if not path.exists():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(xml)
        tmp.replace(path)
    return path
