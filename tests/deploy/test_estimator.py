"""The Pinocchio posture estimator against C MuJoCo's ground truth while the robot stands."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deploy.estimator import PostureEstimator
from deploy.messages import CommandFlag, CommandMode, JointCommand
from robots.go1 import constants as robot
from sim.bridge import BridgeConfig, SimBridge

TOLERANCE_M = 0.01


def hold_default_pose(bridge: SimBridge, steps: int, release: bool) -> None:
    bridge.apply_command(
        JointCommand(
            mode=CommandMode.PD,
            flags=int(CommandFlag.RELEASE_STAND) if release else 0,
            q_des_rad=np.array(robot.DEFAULT_JOINT_POS_RAD),
            kp_nm_rad=np.array(robot.KP_NM_RAD),
            kd_nms_rad=np.array(robot.KD_NMS_RAD),
        )
    )
    for _ in range(steps):
        bridge.step()


@pytest.mark.parametrize(
    "scene, slope_deg, stand",
    [("flat", 0.0, False), ("flat", 0.0, True), ("ramp", 30.0, True)],
    ids=["flat-free", "flat-stand", "ramp30-stand"],
)
def test_heights_match_truth_within_1cm(scene, slope_deg, stand):
    """Standing in the default pose (free on flat ground, or held on the stand with the feet on the
    ground, flat or on a ramp), the estimator's base and corner heights above the ground plane are
    within 1 cm of the bridge's ground truth and its pitch within 1 degree."""
    bridge = SimBridge(BridgeConfig(scene=scene, slope_deg=slope_deg, stand=stand))
    hold_default_pose(bridge, 600, release=not stand)
    estimator = PostureEstimator()
    for _ in range(5):
        hold_default_pose(bridge, 20, release=not stand)
        state, truth = bridge.robot_state(), bridge.truth()
        assert state.foot_contact.sum() >= 3
        est = estimator.update(state.q_rad, state.imu_quat_wxyz, state.foot_contact)
        assert abs(est.posture.base_height_m - truth.base_height_m) < TOLERANCE_M
        np.testing.assert_array_less(np.abs(est.posture.corner_heights_m - truth.corner_heights_m), TOLERANCE_M)
        assert abs(math.degrees(est.posture.pitch_rad - truth.pitch_rad)) < 1.0
        np.testing.assert_allclose(est.ground_normal, truth.ground_normal, atol=0.02)
    if slope_deg:
        # The plane fit found the slope: the ground normal leans by the ramp angle.
        assert math.degrees(math.acos(est.ground_normal[2])) == pytest.approx(slope_deg, abs=1.0)


def test_fewer_feet_keep_the_plane_normal():
    bridge = SimBridge(BridgeConfig(stand=False))
    hold_default_pose(bridge, 600, release=True)
    state, truth = bridge.robot_state(), bridge.truth()
    estimator = PostureEstimator()
    estimator.update(state.q_rad, state.imu_quat_wxyz, state.foot_contact)
    two_feet = np.array([1, 0, 0, 1], dtype=np.uint8)
    est = estimator.update(state.q_rad, state.imu_quat_wxyz, two_feet)
    assert est.contact_count == 2 and abs(est.posture.base_height_m - truth.base_height_m) < TOLERANCE_M
    held = estimator.update(state.q_rad, state.imu_quat_wxyz, np.zeros(4, dtype=np.uint8))
    assert held.contact_count == 0 and held.posture == est.posture
