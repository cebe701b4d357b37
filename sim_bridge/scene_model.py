"""Build the MuJoCo model of one scene variation: the robot MJCF + table, floor, objects, camera jitter,
and the variation's visual randomisation (lighting, colours; :class:`sim_bridge.scenes.VisualVariation`).

The robot part is :func:`g1_description.robot_mjcf_path` unchanged (the file the controller
loads into pinocchio), so simulator and controller share one kinematic model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from g1_description import GRIPPER_JOINT, TCP_OFFSET_IN_WRIST, WRIST_BODY, robot_mjcf_path
from g1_description import gripper as grip
from g1_description.robot_mjcf import HEAD_CAMERA_NAME, HEAD_CAMERA_PITCH_DOWN, HEAD_CAMERA_POS_IN_TORSO
from lcm_types.joints import Arm
from sim_bridge.objects import CATALOGUE, DISTRACTORS, add_object
from sim_bridge.scenes import (
    TABLE_CENTER_XY,
    TABLE_HALF_SIZE,
    TABLE_TOP_Z,
    SceneVariation,
    VisualVariation,
    nominal_wrist_rotation,
)

__all__ = ["HeldPose", "build_scene_model", "held_pose_in_wrist", "weld_name"]

TIMESTEP = 0.002  # [s] physics step: 10 steps per 20 ms control period


def weld_name(arm: Arm) -> str:
    """Name of the weld equality that attaches a start-held object to ``arm``'s wrist."""
    return f"{'left' if arm == Arm.LEFT else 'right'}_hold"


@dataclass(frozen=True)
class HeldPose:
    """Pose of a held object in the wrist-yaw frame ([m], quaternion w x y z) and its gripper angle [rad]."""

    pos: np.ndarray
    quat: np.ndarray
    gripper_q: float


def held_pose_in_wrist(arm: Arm, kind: str) -> HeldPose:
    """Where a start-held object sits between the jaws: centred on the jaw bisector at the TCP radius.

    The gripper angle is the one at which the jaws just touch the object's nominal width.
    """
    spec = CATALOGUE[kind]
    q = grip.gripper_angle_for_width(spec.nominal_width_m)
    s = grip.side_sign(arm)
    bisector = -s * grip.FIXED_JAW_TILT + s * (grip.GRIPPER_Q_MAX - q) / 2.0
    pivot = grip.JAW_PIVOT_IN_WRIST * np.array([1.0, s, 1.0])
    pos = pivot + grip.JAW_TCP_RADIUS * np.array([math.cos(bisector), math.sin(bisector), 0.0])
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    if kind == "egg":  # long axis along the palm normal: its round section lies between the jaws
        quat = np.array([math.sqrt(0.5), 0.0, -math.sqrt(0.5), 0.0])
    if kind == "sauce_bottle":  # as upright as a turn about the jaws' closing axis (wrist y) makes it
        # at the nominal arm pose (the hand is pitched down there): held along the palm normal it
        # would lean ~20 deg and topple when placed. Only about wrist y, so the jaws still see its 56 mm.
        up = nominal_wrist_rotation(arm).T @ np.array([0.0, 0.0, 1.0])  # world up in the wrist frame
        phi = math.atan2(up[0], up[2])
        quat = np.array([math.cos(phi / 2.0), 0.0, math.sin(phi / 2.0), 0.0])
    if kind == "fork":  # back of the handle at the TCP, tines forward along the hand axis
        pos = np.array([TCP_OFFSET_IN_WRIST[arm][0] - 0.02, pos[1], 0.0])
    return HeldPose(pos, quat, q)


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _camera_quat(pitch_down: float, yaw: float) -> list[float]:
    fwd = np.array([math.cos(pitch_down) * math.cos(yaw), math.cos(pitch_down) * math.sin(yaw), -math.sin(pitch_down)])
    x_axis = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    y_axis = np.cross(-fwd, x_axis)
    z_axis = -fwd
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x_axis, y_axis, z_axis]).ravel())
    return quat.tolist()


def _shaded(rgba: tuple[float, float, float, float], factors: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """``rgba`` with its colour channels scaled by ``factors`` and clipped to [0, 1]."""
    return (*np.clip(np.asarray(rgba[:3]) * np.asarray(factors), 0.0, 1.0).tolist(), rgba[3])  # type: ignore[return-value]


def build_scene_model(var: SceneVariation) -> mujoco.MjModel:
    """Compile the scene of ``var``: robot, floor, table, objects; held objects get a weld to their wrist.

    Held objects are placed at the origin here; :class:`sim_bridge.sim.G1Sim` moves them into the
    hand at reset (their pose depends on the arm start pose).
    """
    spec = mujoco.MjSpec.from_file(str(robot_mjcf_path()))
    spec.modelname = f"g1_{var.scene}_{var.seed}"
    spec.option.timestep = TIMESTEP
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.visual.quality.shadowsize = 0
    vis = var.visual or VisualVariation((0.0, 0.0, -1.0), 0.0, 0.35, 0.6, (0.62, 0.48, 0.33, 1.0),
                                        (0.45, 0.45, 0.48, 1.0), (0.78, 0.76, 0.72, 1.0))
    spec.visual.headlight.ambient = [vis.headlight_ambient] * 3
    spec.visual.headlight.diffuse = [vis.headlight_diffuse] * 3
    world = spec.worldbody
    if vis.light_diffuse > 0.0:  # the seed's "sun": direction and intensity vary, never casts shadows (they are off)
        world.add_light(name="scene_light", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0.5, 0.0, 3.0],
                        dir=list(vis.light_dir), diffuse=[vis.light_diffuse] * 3, ambient=[0.0, 0.0, 0.0],
                        specular=[0.1, 0.1, 0.1], castshadow=False)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3.0, 3.0, 0.05], rgba=list(vis.floor_rgba))
    # A backdrop wall so the top of the head-camera image is a room, not the black void (no skybox).
    world.add_geom(name="backdrop", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 3.0, 1.5], pos=[1.8, 0.0, 1.5],
                   rgba=list(vis.backdrop_rgba), contype=0, conaffinity=0)
    table = world.add_body(name="table", pos=[TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], TABLE_TOP_Z])
    table.add_geom(name="table_top", type=mujoco.mjtGeom.mjGEOM_BOX, size=[TABLE_HALF_SIZE[0], TABLE_HALF_SIZE[1], 0.02],
                   pos=[0.0, 0.0, -0.02], rgba=list(vis.table_rgba), friction=[1.0, 0.01, 0.001])
    for ix in (-1, 1):
        for iy in (-1, 1):
            table.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, TABLE_TOP_Z / 2 - 0.02],
                           pos=[ix * (TABLE_HALF_SIZE[0] - 0.03), iy * (TABLE_HALF_SIZE[1] - 0.03), -TABLE_TOP_Z / 2],
                           rgba=[0.4, 0.3, 0.2, 1.0], contype=0, conaffinity=0)
    for obj in var.objects:
        ospec = CATALOGUE.get(obj.kind) or DISTRACTORS[obj.kind]
        rgba = _shaded(obj.rgba or ospec.rgba, vis.shade_of(obj.name))
        if not ospec.free:  # fixtures are part of the table
            local = (obj.pos[0] - TABLE_CENTER_XY[0], obj.pos[1] - TABLE_CENTER_XY[1], obj.pos[2] - TABLE_TOP_Z)
            add_object(table, ospec, obj.name, pos=local, quat=_yaw_quat(obj.yaw), rgba=rgba)
            continue
        pos = (0.0, 0.0, 0.0) if obj.held_by is not None else obj.pos
        add_object(world, ospec, obj.name, pos=pos, quat=_yaw_quat(obj.yaw), rgba=rgba)
        if obj.held_by is not None:
            held = held_pose_in_wrist(obj.held_by, obj.kind)
            spec.add_equality(name=weld_name(obj.held_by), type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                              name1=WRIST_BODY[obj.held_by], name2=obj.name,
                              data=[0, 0, 0, *held.pos.tolist(), *held.quat.tolist(), 1.0, 0.0],
                              solref=[0.01, 1.0])
            if not ospec.held_contacts:
                side = "left" if obj.held_by == Arm.LEFT else "right"
                for hand_body in (WRIST_BODY[obj.held_by], f"{side}_moving_jaw"):
                    spec.add_exclude(bodyname1=hand_body, bodyname2=obj.name)
    cam = spec.camera(HEAD_CAMERA_NAME)
    cam.pos = (HEAD_CAMERA_POS_IN_TORSO + np.asarray(var.camera_pos_offset)).tolist()
    cam.quat = _camera_quat(HEAD_CAMERA_PITCH_DOWN + var.camera_pitch_offset, var.camera_yaw_offset)
    _ = GRIPPER_JOINT  # the gripper joints come with the robot MJCF
    return spec.compile()
