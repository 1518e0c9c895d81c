"""User-facing errors. The CLI prints these as one line (no traceback) and exits with status 2."""


class UserError(Exception):
    """A mistake in the user's input; reported as one line, without a traceback."""


USER_ERROR_TYPES: dict[str, tuple[str, ...]] = {
    "go1_stl.errors": ("UserError",),
    "go1_stl.observation": ("LayoutMismatch",),
    "go1_stl.targets": ("TargetError",),
    "go1_stl.export": ("PolicyFileError",),
    "go1_stl.train.config": ("TrainConfigError",),
    "go1_stl.train.checkpoint": ("CheckpointError",),
    "robots.go1.scenes": ("RobotModelError",),
    "sim.config": ("EnvConfigError",),
}
"""module -> error classes that mean "bad input". Only modules already imported are consulted, so
reporting an error never imports torch or warp."""


def loaded_user_error_types() -> tuple[type[BaseException], ...]:
    import sys

    types: list[type[BaseException]] = [FileNotFoundError]
    for module_name, class_names in USER_ERROR_TYPES.items():
        module = sys.modules.get(module_name)
        if module is not None:
            types.extend(getattr(module, name) for name in class_names)
    return tuple(types)
