"""The G1 arm kinematic/dynamic model the controller uses (pinocchio), built from the sim's MJCF.

The simulator and the controller must share one kinematic model, so the model comes from
:mod:`g1_description`: ``robot_mjcf_path()`` (the robot-only MJCF of the exact sim model: fixed
pelvis, gripper joints, TCP sites). Every
joint but the 14 arm joints is locked with ``pin.buildReducedModel`` (free base at
``PELVIS_POS_WORLD`` with identity orientation, waist and legs at 0, grippers at 0), so the
reduced model's world frame is the simulator's world frame. The hand point is the ``TCP_SITE``
frame when the MJCF has it, else a frame added at ``TCP_OFFSET_IN_WRIST`` in the wrist-yaw body.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

import g1_description
from g1_description.robot import JOINTS_PER_ARM, NUM_ARM_JOINTS
from lcm_types.joints import ARM_JOINT_NAMES, Arm
from rt_controller.errors import ModelError

__all__ = ["ArmModel", "model_source_path"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def model_source_path() -> Path:
    """The MJCF the model is built from: ``g1_description.robot_mjcf_path()``."""
    try:
        return Path(g1_description.robot_mjcf_path())
    except g1_description.G1AssetError as exc:
        raise ModelError(str(exc)) from exc


class ArmModel:
    """Pinocchio model of the two 7-DoF arms (everything else locked).

    All joint vectors are in the contract's 14-joint order (:class:`lcm_types.joints.ArmJoint`).

    Attributes:
        model: the reduced pinocchio model (nq = nv = 14).
        data: its data (mutated by every call: one ArmModel per thread).
        source: the MJCF it was built from.
        q_lower: [rad] joint lower limits, shape (14,).
        q_upper: [rad] joint upper limits, shape (14,).
        tcp_frame: pinocchio frame id of each hand's TCP.
        arm_slice: slice of each arm's 7 joints in the 14-vector.
    """

    def __init__(self, mjcf: str | Path | None = None) -> None:
        self.source = Path(mjcf) if mjcf is not None else model_source_path()
        try:
            full = pin.buildModelFromMJCF(str(self.source))
        except Exception as exc:  # pinocchio raises RuntimeError/ValueError on parse problems
            raise ModelError(f"{self.source}: pinocchio could not build the model: {exc}") from exc
        missing = [n for n in ARM_JOINT_NAMES if not full.existJointName(n)]
        if missing:
            raise ModelError(f"{self.source}: arm joints missing from the model: {missing}")
        q_ref = pin.neutral(full)
        for jid in range(1, full.njoints):
            if full.joints[jid].nq == 7:  # the free base: pelvis fixed at its standing pose
                i = full.joints[jid].idx_q
                q_ref[i : i + 3] = g1_description.PELVIS_POS_WORLD
                q_ref[i + 3 : i + 7] = (0.0, 0.0, 0.0, 1.0)
        lock = [jid for jid in range(1, full.njoints) if full.names[jid] not in ARM_JOINT_NAMES]
        self.model = pin.buildReducedModel(full, lock, q_ref) if lock else full
        names = list(self.model.names)[1:]
        if sorted(names) != sorted(ARM_JOINT_NAMES) or self.model.nq != NUM_ARM_JOINTS or self.model.nv != NUM_ARM_JOINTS:
            raise ModelError(f"{self.source}: reduced model has joints {names}, expected the 14 arm joints")
        # Contract order -> model order (identical for Menagerie, but never assumed).
        self._perm = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in ARM_JOINT_NAMES])
        self._identity = bool(np.all(self._perm == np.arange(NUM_ARM_JOINTS)))
        self.q_lower = self.model.lowerPositionLimit[self._perm].copy()
        self.q_upper = self.model.upperPositionLimit[self._perm].copy()
        self.tcp_frame: dict[Arm, int] = {arm: self._tcp_frame(arm) for arm in Arm}
        self.arm_slice: dict[Arm, slice] = {arm: slice(JOINTS_PER_ARM * int(arm), JOINTS_PER_ARM * (int(arm) + 1))
                                             for arm in Arm}
        self._tcp_left, self._tcp_right = self.tcp_frame[Arm.LEFT], self.tcp_frame[Arm.RIGHT]
        self._cols_left: np.ndarray | slice = self._perm[self.arm_slice[Arm.LEFT]]
        self._cols_right: np.ndarray | slice = self._perm[self.arm_slice[Arm.RIGHT]]
        self.data = self.model.createData()
        # The two TCP placements in ``data.oMf``, held once: each element is a live reference into the
        # vector (it reads what the last kinematics call wrote and keeps the vector alive), and looking
        # ``data.oMf`` up through the binding costs several microseconds a time.
        self._oMf_left, self._oMf_right = self.data.oMf[self._tcp_left], self.data.oMf[self._tcp_right]
        self._zero = np.zeros(NUM_ARM_JOINTS)
        # The last kinematics and gravity evaluated, per joint vector (bytes of q): a repeated q is not recomputed.
        self._kin_key: bytes | None = None
        self._kin: tuple[np.ndarray, np.ndarray, np.ndarray | None] = (self._zero, self._zero, None)
        self._grav_key: bytes | None = None
        self._grav = self._zero
        if self._identity:  # the arms' columns as slices: a view instead of a gather
            self._cols_left, self._cols_right = slice(0, JOINTS_PER_ARM), slice(JOINTS_PER_ARM, NUM_ARM_JOINTS)

    def _tcp_frame(self, arm: Arm) -> int:
        site = g1_description.TCP_SITE[arm]
        if self.model.existFrame(site):
            return int(self.model.getFrameId(site))
        body = g1_description.WRIST_BODY[arm]
        if not self.model.existFrame(body):
            raise ModelError(f"{self.source}: neither TCP site {site!r} nor wrist body {body!r} in the model")
        parent = self.model.frames[self.model.getFrameId(body)]
        offset = pin.SE3(np.eye(3), np.asarray(g1_description.TCP_OFFSET_IN_WRIST[arm], dtype=float))
        frame = pin.Frame(site, parent.parentJoint, self.model.getFrameId(body), parent.placement * offset,
                          pin.FrameType.OP_FRAME)
        return int(self.model.addFrame(frame))

    def to_model(self, q: np.ndarray) -> np.ndarray:
        """Contract-order joint vector -> pinocchio order, shape (14,)."""
        return q if self._identity else q[self._inv_perm()]

    def _inv_perm(self) -> np.ndarray:
        inv = np.empty(NUM_ARM_JOINTS, dtype=int)
        inv[self._perm] = np.arange(NUM_ARM_JOINTS)
        return inv

    def _key(self, q: np.ndarray) -> bytes | None:
        """The cache key of a joint vector (``None``: not cached, e.g. not float64)."""
        return q.tobytes() if isinstance(q, np.ndarray) and q.dtype == np.float64 else None

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP poses of both hands (read-only arrays: the same ones for a repeated ``q``).

        Args:
            q: [rad] joint positions, shape (14,), contract order.

        Returns:
            (positions (2, 3) [m] world, rotations (2, 3, 3) world-from-TCP), row = Arm.
        """
        key = self._key(q)
        if key is not None and key == self._kin_key:
            return self._kin[0], self._kin[1]
        pin.framesForwardKinematics(self.model, self.data, self.to_model(q))
        pos, rot = self._poses()
        self._kin_key, self._kin = key, (pos, rot, None)
        return pos, rot

    def _poses(self) -> tuple[np.ndarray, np.ndarray]:
        L, R = self._oMf_left, self._oMf_right  # each property is a view into the placement: np.array copies
        pos, rot = np.array((L.translation, R.translation)), np.array((L.rotation, R.rotation))
        pos.flags.writeable = rot.flags.writeable = False
        return pos, rot

    def jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TCP poses and world-aligned 6×7 Jacobians of each arm (forward kinematics included).

        Computed once per joint vector: a caller that asks again with the same ``q`` (same bytes) gets
        the same read-only arrays (e.g. the controller's measured pose and the IK's first iterate
        when the robot sits exactly at the last command).

        Args:
            q: [rad] joint positions, shape (14,), contract order.

        Returns:
            (positions (2, 3) [m], rotations (2, 3, 3), jacobians (2, 6, 7): rows [linear; angular],
            columns the arm's 7 joints in contract order).
        """
        key = self._key(q)
        if key is not None and key == self._kin_key and self._kin[2] is not None:
            return self._kin  # type: ignore[return-value]  # jac checked above
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, self.to_model(q))
        pin.updateFramePlacements(model, data)
        pos, rot = self._poses()
        jac = np.array((pin.getFrameJacobian(model, data, self._tcp_left, _LWA)[:, self._cols_left],
                        pin.getFrameJacobian(model, data, self._tcp_right, _LWA)[:, self._cols_right]))
        jac.flags.writeable = False
        self._kin_key, self._kin = key, (pos, rot, jac)
        return pos, rot, jac

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque tau_ff = RNEA(q, 0, 0), shape (14,) [N m], contract order (read-only; cached
        for a repeated ``q``, e.g. every tick of a hold)."""
        key = self._key(q)
        if key is not None and key == self._grav_key:
            return self._grav
        tau = np.asarray(pin.rnea(self.model, self.data, self.to_model(q), self._zero, self._zero))[self._perm]
        tau.flags.writeable = False
        self._grav_key, self._grav = key, tau
        return tau
