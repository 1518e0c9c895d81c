"""Policy export: ONNX + TorchScript + the `policy.json` sidecar the deploy node needs.

`export_policy` takes the trained actor (rsl-rl 5.5.1's `MLPModel` with its empirical observation
normaliser inside, or any module mapping a float32 observation (B, POLICY_OBS_DIM) to actions
(B, 12)) and writes `policy.onnx` (input `obs`, output `actions`, dynamic batch), `policy.pt`
and `policy.json`. `load_policy_sidecar` is the deploy side's reader: it needs no torch.

Sidecar (format "go1-stl-policy", format_version 1):
    created, go1_stl_version, observation (go1_stl.observation.layout_dict()),
    robot {joint_names, default_joint_pos_rad, kp, kd, torque_limit_nm, joint_lower_rad,
           joint_upper_rad, action_scale_rad}, control {rate_hz, pd_rate_hz}, target,
    onnx {file, input, output, opset, max_abs_diff_vs_torch}, torchscript, run
"""

from __future__ import annotations

import datetime as _dt
import json
import contextlib
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import go1_stl
from go1_stl.observation import ACTION_DIM, POLICY_OBS_DIM, LayoutMismatch, check_layout, layout_dict
from robots.go1 import constants as robot

SIDECAR_FORMAT = "go1-stl-policy"
SIDECAR_FORMAT_VERSION = 1
SIDECAR_FILE = "policy.json"
ONNX_FILE = "policy.onnx"
TORCHSCRIPT_FILE = "policy.pt"
ONNX_INPUT = "obs"
ONNX_OUTPUT = "actions"
ONNX_OPSET = 18
ONNX_TOLERANCE = 1e-5
"""Largest |onnxruntime - torch| accepted on the export check."""
_CHECK_BATCH = 64


class PolicyFileError(ValueError):
    """A policy that cannot be exported or loaded (missing, corrupted, mismatched); one line."""


@dataclass(frozen=True)
class ExportPaths:
    onnx: Path
    torchscript: Path
    sidecar: Path


def robot_dict() -> dict[str, Any]:
    return {
        "joint_names": list(robot.JOINT_NAMES),
        "default_joint_pos_rad": list(robot.DEFAULT_JOINT_POS_RAD),
        "kp": list(robot.KP_NM_RAD),
        "kd": list(robot.KD_NMS_RAD),
        "torque_limit_nm": list(robot.TORQUE_LIMIT_NM),
        "joint_lower_rad": list(robot.JOINT_LOWER_RAD),
        "joint_upper_rad": list(robot.JOINT_UPPER_RAD),
        "action_scale_rad": robot.ACTION_SCALE_RAD,
    }


def _export_modules(policy):
    """(module for ONNX, module for TorchScript, whether to script it) on the CPU in eval mode."""
    import copy

    if hasattr(policy, "as_onnx") and hasattr(policy, "as_jit"):
        # rsl-rl models: their export wrappers take the pre-concatenated observation tensor.
        return policy.as_onnx(verbose=False).cpu().eval(), policy.as_jit().cpu().eval(), True
    module = copy.deepcopy(policy).cpu().eval()
    return module, module, False


@contextlib.contextmanager
def _quiet_logger(name: str):
    logger = logging.getLogger(name)
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def export_policy(policy, out_dir: Path | str, *, target: dict, run_info: dict | None = None) -> ExportPaths:
    """Write policy.onnx, policy.pt and policy.json to `out_dir`; checks ONNX against torch."""
    import torch

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    onnx_module, jit_module, script = _export_modules(policy)
    probe = torch.zeros(1, POLICY_OBS_DIM)
    with torch.no_grad():
        try:
            shape = tuple(onnx_module(probe).shape)
        except Exception as err:
            raise PolicyFileError(
                f"policy does not accept an observation of shape (1, {POLICY_OBS_DIM}): {str(err).splitlines()[0]}"
            ) from None
    if shape != (1, ACTION_DIM):
        raise PolicyFileError(f"policy maps (1, {POLICY_OBS_DIM}) to {shape}, expected (1, {ACTION_DIM})")

    paths = ExportPaths(out / ONNX_FILE, out / TORCHSCRIPT_FILE, out / SIDECAR_FILE)
    with warnings.catch_warnings(), _quiet_logger("torch.onnx"):
        # torch 2.13 announces the deprecation of TorchScript and of a pytree class on every call,
        # and the ONNX exporter logs one line per torchvision operator it cannot find (we use none).
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message=r".*LeafSpec", category=FutureWarning)
        torch.onnx.export(
            onnx_module,
            (probe,),
            str(paths.onnx),
            input_names=[ONNX_INPUT],
            output_names=[ONNX_OUTPUT],
            opset_version=ONNX_OPSET,
            dynamo=True,
            dynamic_shapes=({0: torch.export.Dim("batch")},),
            external_data=False,
            verbose=False,
        )
        with torch.no_grad():
            scripted = torch.jit.script(jit_module) if script else torch.jit.trace(jit_module, probe)
        scripted.save(str(paths.torchscript))

    max_diff = _check_onnx_matches(paths.onnx, onnx_module)
    sidecar = {
        "format": SIDECAR_FORMAT,
        "format_version": SIDECAR_FORMAT_VERSION,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "go1_stl_version": go1_stl.__version__,
        "observation": layout_dict(),
        "robot": robot_dict(),
        "control": {"rate_hz": robot.CONTROL_RATE_HZ, "pd_rate_hz": robot.PD_RATE_HZ},
        "target": dict(target),
        "onnx": {"file": ONNX_FILE, "input": ONNX_INPUT, "output": ONNX_OUTPUT, "opset": ONNX_OPSET, "max_abs_diff_vs_torch": max_diff},
        "torchscript": TORCHSCRIPT_FILE,
        "run": run_info,
    }
    paths.sidecar.write_text(json.dumps(sidecar, indent=2) + "\n")
    return paths


def _check_onnx_matches(onnx_path: Path, module) -> float:
    import onnxruntime as ort
    import torch

    obs = np.random.default_rng(0).standard_normal((_CHECK_BATCH, POLICY_OBS_DIM)).astype(np.float32)
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    ours = session.run([ONNX_OUTPUT], {ONNX_INPUT: obs})[0]
    with torch.no_grad():
        theirs = module(torch.from_numpy(obs)).numpy()
    max_diff = float(np.max(np.abs(ours - theirs)))
    if not max_diff <= ONNX_TOLERANCE:
        raise PolicyFileError(f"exported ONNX differs from the torch policy by {max_diff:.3g} (> {ONNX_TOLERANCE:g})")
    return max_diff


@dataclass(frozen=True)
class PolicySidecar:
    """A validated sidecar and the files it names."""

    path: Path
    data: dict[str, Any]

    @property
    def onnx_path(self) -> Path:
        return self.path.parent / self.data["onnx"]["file"]

    @property
    def target(self) -> dict[str, Any]:
        return self.data["target"]

    @property
    def robot(self) -> dict[str, Any]:
        return self.data["robot"]


def resolve_sidecar_path(path: Path | str) -> Path:
    """POLICY may be the export folder, its policy.json or its policy.onnx."""
    p = Path(path)
    if p.is_dir():
        return p / SIDECAR_FILE
    if p.suffix == ".onnx":
        return p.with_name(SIDECAR_FILE)
    return p


def load_policy_sidecar(path: Path | str) -> PolicySidecar:
    """Read and validate a sidecar (format, version, observation layout, robot, files)."""
    sidecar_path = resolve_sidecar_path(path)
    if not sidecar_path.is_file():
        raise PolicyFileError(f"policy sidecar not found: {sidecar_path} (give the export folder, policy.json or policy.onnx)")
    try:
        data = json.loads(sidecar_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise PolicyFileError(f"policy sidecar {sidecar_path} is corrupted: {str(err).splitlines()[0]}") from None
    if not isinstance(data, dict) or data.get("format") != SIDECAR_FORMAT:
        raise PolicyFileError(f"{sidecar_path} is not a go1-stl policy sidecar (format must be '{SIDECAR_FORMAT}')")
    if data.get("format_version") != SIDECAR_FORMAT_VERSION:
        raise PolicyFileError(
            f"{sidecar_path} has format_version {data.get('format_version')!r}; this code reads version "
            f"{SIDECAR_FORMAT_VERSION}: re-export the policy"
        )
    for key in ("observation", "robot", "control", "target", "onnx"):
        if not isinstance(data.get(key), dict):
            raise PolicyFileError(f"{sidecar_path} lacks the '{key}' section")
    try:
        check_layout(data["observation"])
    except LayoutMismatch as err:
        raise PolicyFileError(f"{sidecar_path} does not match this code's observation layout: {err}") from None
    ours = robot_dict()
    for key, value in ours.items():
        if data["robot"].get(key) != value:
            raise PolicyFileError(
                f"{sidecar_path}: robot field '{key}' differs: policy has {data['robot'].get(key)!r}, this code has {value!r}"
            )
    if data["control"].get("rate_hz") != robot.CONTROL_RATE_HZ:
        raise PolicyFileError(f"{sidecar_path}: control rate {data['control'].get('rate_hz')} Hz, this node runs {robot.CONTROL_RATE_HZ:g} Hz")
    if not isinstance(data["target"].get("height_m"), (int, float)):
        raise PolicyFileError(f"{sidecar_path}: target lacks a numeric 'height_m'")
    sidecar = PolicySidecar(sidecar_path, data)
    for key in ("file", "input", "output"):
        if not isinstance(data["onnx"].get(key), str):
            raise PolicyFileError(f"{sidecar_path}: onnx section lacks '{key}'")
    if not sidecar.onnx_path.is_file():
        raise PolicyFileError(f"policy file not found: {sidecar.onnx_path} (named by {sidecar_path})")
    return sidecar
