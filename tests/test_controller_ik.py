"""IK, forward kinematics and gravity on the real G1 model (the simulator's MJCF)."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

import g1_description
from lcm_types.joints import Arm
from rt_controller.fake_robot import READY_Q
from rt_controller.ik import DlsIk
from rt_controller.model import ArmModel, model_source_path
from rt_controller.safety import joint_target_bounds

MARGIN = 0.05


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel()


@pytest.fixture(scope="module")
def ik(model: ArmModel) -> DlsIk:
    lo, hi = joint_target_bounds(model.q_lower, model.q_upper, MARGIN)
    return DlsIk(model, lo, hi, damping=0.01, rot_weight=0.3, iterations=1, posture_gain=0.0)


def test_model_is_the_simulators_robot_mjcf(model: ArmModel) -> None:
    if hasattr(g1_description, "robot_mjcf_path"):
        assert model.source == g1_description.robot_mjcf_path()
    else:
        assert model.source == g1_description.menagerie_g1_xml()
    assert model.source == model_source_path()
    assert model.model.nq == 14
    # URDF facts from DESIGN.md: asymmetric shoulder-roll limits.
    assert model.q_lower[1] == pytest.approx(-1.588, abs=1e-3) and model.q_upper[1] == pytest.approx(2.252, abs=1e-3)
    assert model.q_lower[8] == pytest.approx(-2.252, abs=1e-3) and model.q_upper[8] == pytest.approx(1.588, abs=1e-3)


def test_tcp_is_the_offset_point_of_the_wrist(model: ArmModel) -> None:
    q = READY_Q.copy()
    pos, _ = model.fk(q)
    pin.framesForwardKinematics(model.model, model.data, q)
    for arm in Arm:
        wrist = model.data.oMf[model.model.getFrameId(g1_description.WRIST_BODY[arm])]
        expected = wrist.act(np.asarray(g1_description.TCP_OFFSET_IN_WRIST[arm]))
        np.testing.assert_allclose(pos[arm], expected, atol=1e-6)
    assert pos[Arm.LEFT][1] > 0 > pos[Arm.RIGHT][1]  # left hand on +y


def test_jacobian_matches_finite_differences(model: ArmModel) -> None:
    q = READY_Q + 0.1
    pos, _, jac = model.jacobians(q)
    eps = 1e-7
    for arm in Arm:
        for j in range(7):
            dq = np.zeros(14)
            dq[7 * arm + j] = eps
            fd = (model.fk(q + dq)[0][arm] - pos[arm]) / eps
            np.testing.assert_allclose(jac[arm, :3, j], fd, atol=1e-5)


def test_gravity_is_rnea_at_rest(model: ArmModel) -> None:
    q = READY_Q.copy()
    expected = pin.computeGeneralizedGravity(model.model, model.data, q)
    np.testing.assert_allclose(model.gravity(q), expected, atol=1e-9)
    assert np.abs(model.gravity(q)).max() > 0.5  # the arms have weight


@pytest.mark.parametrize("offset", [(0.05, 0.0, -0.05), (0.0, -0.06, 0.04), (0.08, 0.03, 0.0), (-0.04, 0.02, -0.08)])
def test_converges_to_reachable_targets_with_decreasing_error(model: ArmModel, ik: DlsIk, offset) -> None:
    q0 = READY_Q.copy()
    pos0, rot0 = model.fk(q0)
    # Reachable by construction: the FK of a nearby configuration, with its orientation.
    target = pos0 + np.array([[offset[0], -offset[1], offset[2]], offset])
    q = q0
    errors = []
    for _ in range(30):
        res = ik.solve(q, target, rot0)
        q = res.q
        errors.append(float(res.pos_residual.max()))
    assert errors[-1] < 1e-4, errors
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(errors)), "IK error increased"
    assert np.all(q >= ik.lower) and np.all(q <= ik.upper)


def test_unreachable_targets_respect_joint_limits(model: ArmModel, ik: DlsIk) -> None:
    q0 = READY_Q.copy()
    pos0, rot0 = model.fk(q0)
    target = pos0 + np.array([[1.0, 1.0, 0.5], [1.0, -1.0, -0.5]])  # a metre away: out of reach
    q = q0
    errors = []
    for _ in range(60):
        res = ik.solve(q, target, rot0)
        q = res.q
        errors.append(float(res.pos_residual.max()))
        assert res.ok
        assert np.all(q >= ik.lower - 1e-12) and np.all(q <= ik.upper + 1e-12)
    assert errors[-1] > 0.3  # it cannot get there...
    assert errors[-1] <= errors[0]  # ...but it gets closer, never further
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(errors))


def test_joint_target_bounds_shrink_limits_by_the_margin(model: ArmModel) -> None:
    lo, hi = joint_target_bounds(model.q_lower, model.q_upper, MARGIN)
    np.testing.assert_allclose(lo, model.q_lower + MARGIN)
    np.testing.assert_allclose(hi, model.q_upper - MARGIN)
