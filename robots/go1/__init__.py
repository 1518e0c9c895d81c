"""The Unitree Go1: MJCF description, scenes and constants."""

from robots.go1 import constants
from robots.go1.scenes import (
    ROBOT_XML,
    SCENE_NAMES,
    RobotModelError,
    home_state,
    load_robot,
    load_scene,
    scene_spec,
)

__all__ = [
    "ROBOT_XML",
    "SCENE_NAMES",
    "RobotModelError",
    "constants",
    "home_state",
    "load_robot",
    "load_scene",
    "scene_spec",
]
