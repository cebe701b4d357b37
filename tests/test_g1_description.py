"""The robot-only MJCF: pinocchio loads it and its TCP frames match MuJoCo's sites (one kinematic model)."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from g1_description import (
    GRIPPER_JOINT,
    GRIPPER_Q_MAX,
    PELVIS_POS_WORLD,
    TCP_SITE,
    gripper_angle_for_width,
    gripper_aperture,
    gripper_max_width,
    robot_mjcf_path,
)
from lcm_types.joints import ARM_JOINT_NAMES, Arm


def test_pinocchio_fk_of_tcp_equals_mujoco_site() -> None:
    path = robot_mjcf_path()
    pm = pin.buildModelFromMJCF(str(path))
    pd = pm.createData()
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    assert pm.nq == m.nq == 16
    assert [n for n in pm.names[1:]] == [m.joint(i).name for i in range(m.njnt)]
    assert set(ARM_JOINT_NAMES) | {GRIPPER_JOINT[a] for a in Arm} == set(pm.names[1:])
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        pin.framesForwardKinematics(pm, pd, q)
        for arm in Arm:
            frame = pd.oMf[pm.getFrameId(TCP_SITE[arm])]
            np.testing.assert_allclose(frame.translation, d.site(TCP_SITE[arm]).xpos, atol=1e-9)
            np.testing.assert_allclose(frame.rotation, d.site(TCP_SITE[arm]).xmat.reshape(3, 3), atol=1e-9)
    np.testing.assert_allclose(d.body("pelvis").xpos, PELVIS_POS_WORLD)


def test_robot_mjcf_is_cached_and_self_contained() -> None:
    path = robot_mjcf_path()
    assert path == robot_mjcf_path()
    text = path.read_text()
    assert "<include" not in text and "freejoint" not in text and "hip" not in text and "waist_yaw_joint" not in text


def test_gripper_aperture_inverse_and_limits() -> None:
    for w in (0.016, 0.044, 0.06, 0.067):
        q = gripper_angle_for_width(w)
        assert 0.0 < q < GRIPPER_Q_MAX
        assert abs(gripper_aperture(q) - w) < 1e-12
    assert gripper_angle_for_width(1.0) == 0.0
    assert gripper_angle_for_width(0.0) == GRIPPER_Q_MAX
    assert gripper_aperture(GRIPPER_Q_MAX) == 0.0
    assert 0.085 < gripper_max_width() < 0.095
