"""The Unitree Go1: MJCF description, scenes and constants.

The scene names load lazily, so `from robots.go1 import constants` does not import mujoco: a command
that renders must still be able to choose MuJoCo's OpenGL backend (MUJOCO_GL, read at import).
"""

from __future__ import annotations

import importlib
from typing import Any

from robots.go1 import constants

_SCENE_EXPORTS: tuple[str, ...] = (
    "ROBOT_XML", "SCENE_NAMES", "RobotModelError", "home_state", "load_robot", "load_scene", "scene_spec",
)

__all__ = sorted(("constants", *_SCENE_EXPORTS))


def __getattr__(name: str) -> Any:
    if name in _SCENE_EXPORTS:
        return getattr(importlib.import_module("robots.go1.scenes"), name)
    raise AttributeError(f"module 'robots.go1' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_SCENE_EXPORTS))
