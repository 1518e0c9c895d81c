"""Posture estimator: base height, trunk-corner heights, pitch and roll above the local ground from
leg kinematics (Pinocchio, the same MJCF as the simulator) and the IMU orientation.

The trunk is placed at the origin of a gravity-aligned frame with the IMU's orientation; the feet
in contact give the ground: a least-squares plane through their centres (3 or 4 feet, so a slope is
found), shifted down by the foot radius. With fewer than 3 feet down the last plane normal is kept
and only its offset is refitted; with none the last estimate is held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deploy.posture import Posture, posture_above_plane
from robots.go1 import constants as robot
from robots.go1.scenes import ROBOT_XML


@dataclass(frozen=True)
class Estimate:
    posture: Posture
    contact_count: int
    ground_normal: np.ndarray


class PostureEstimator:
    def __init__(self) -> None:
        import pinocchio as pin

        self._pin = pin
        self._model = pin.buildModelFromMJCF(str(ROBOT_XML))
        self._data = self._model.createData()
        names = tuple(self._model.names[2:])
        if names != robot.JOINT_NAMES:
            raise ValueError(f"Pinocchio joint order {names} differs from the Go1 order {robot.JOINT_NAMES}")
        # Sites share names with bodies (FR_foot): pick the operational frames.
        self._foot_frames = [self._model.getFrameId(n, pin.FrameType.OP_FRAME) for n in robot.FOOT_SITE_NAMES]
        self._imu_frame = self._model.getFrameId(robot.IMU_SITE_NAME, pin.FrameType.OP_FRAME)
        self._q = pin.neutral(self._model)
        self._normal = np.array([0.0, 0.0, 1.0])
        self._last: Estimate | None = None

    def foot_positions(self, joint_pos_rad: np.ndarray, imu_quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(foot centres (4, 3), trunk rotation (3, 3)) in the gravity-aligned frame at the trunk origin."""
        w, x, y, z = imu_quat_wxyz
        self._q[0:3] = 0.0
        self._q[3:7] = (x, y, z, w)  # Pinocchio's free flyer stores xyzw; MuJoCo and the IMU give wxyz
        self._q[3:7] /= np.linalg.norm(self._q[3:7])
        self._q[7:] = joint_pos_rad
        self._pin.framesForwardKinematics(self._model, self._data, self._q)
        feet = np.array([self._data.oMf[f].translation for f in self._foot_frames])
        # The IMU site sits at the trunk origin with the trunk's axes.
        imu = self._data.oMf[self._imu_frame]
        return feet - imu.translation, np.array(imu.rotation)

    def update(self, joint_pos_rad: np.ndarray, imu_quat_wxyz: np.ndarray, foot_contact: np.ndarray) -> Estimate:
        feet, rot = self.foot_positions(joint_pos_rad, imu_quat_wxyz)
        down = feet[np.asarray(foot_contact, dtype=bool)]
        if len(down) == 0 and self._last is not None:
            return Estimate(self._last.posture, 0, self._normal.copy())
        if len(down) >= 3:
            centre = down.mean(axis=0)
            normal = np.linalg.svd(down - centre)[2][-1]
            self._normal = normal if normal[2] > 0 else -normal
        elif len(down) == 0:
            # Never seen the ground: assume level ground under the lowest foot.
            down = feet[[int(np.argmin(feet[:, 2]))]]
        offset = float(np.mean(down @ self._normal)) - robot.FOOT_RADIUS_M
        posture = posture_above_plane(np.zeros(3), rot, self._normal, offset)
        self._last = Estimate(posture, int(np.count_nonzero(foot_contact)), self._normal.copy())
        return self._last
