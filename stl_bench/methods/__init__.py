"""The methods beyond PEBBLE: their reward learning (a subclass of the STL-PbRL core's facade, one per
seed) and their agent update (a subclass of `stl_bench.trainer.Trainer`), chosen by the algorithm's
`family` (`stl_bench.algorithms`). A method and its STL variant share a family; the STL variant only
switches the core's self-learning on.

| family        | reward learning (`build_core`)            | trainer (`make_trainer`)                  |
| ------------- | ----------------------------------------- | ----------------------------------------- |
| `sac`, `pebble` | the core (`go1_stl.pbrl.STLPbRL`)       | `Trainer`                                 |
| `surf`        | `surf.SURFCore`                           | `Trainer`                                 |
| `mrn`         | the core                                  | `mrn.MRNTrainer`                          |
| `mrn-fitness` | the core                                  | `mrn.FitnessMRNTrainer`                   |
| `bc-mrn`      | the core                                  | `bc.BCMRNTrainer`                         |
| `rime`        | `rime.RIMECore`                           | `rime.RIMETrainer`                        |
| `qpa`         | `qpa.QPACore`                             | `qpa.QPATrainer`                          |
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import torch

from stl_bench.algorithms import algorithm_spec
from stl_bench.config import RunConfig


def build_core(cfg: RunConfig, core_cfg: Any, input_dim: int, device: torch.device) -> Any:
    """One seed's reward learner (num_envs = 1) for the run's method, from its `STLPbRLCfg`."""
    family = algorithm_spec(cfg.algo).family
    if family == "surf":
        from stl_bench.methods.surf import SURFCore

        return SURFCore(core_cfg, input_dim, device, cfg.method)
    if family == "rime":
        from stl_bench.methods.rime import RIMECore

        return RIMECore(core_cfg, input_dim, device, cfg.method, max_epochs=cfg.reward_learning.reward_epochs)
    if family == "qpa":
        from stl_bench.methods.qpa import QPACore

        return QPACore(core_cfg, input_dim, device, cfg.method)
    from go1_stl.pbrl import STLPbRL

    return STLPbRL(core_cfg, input_dim=input_dim, num_envs=1, device=device)


def trainer_class(algo: str) -> type:
    """The `Trainer` (sub)class that runs `algo`."""
    family = algorithm_spec(algo).family
    if family in ("mrn", "mrn-fitness", "bc-mrn"):
        from stl_bench.methods.bc import BCMRNTrainer
        from stl_bench.methods.mrn import FitnessMRNTrainer, MRNTrainer

        return {"mrn": MRNTrainer, "mrn-fitness": FitnessMRNTrainer, "bc-mrn": BCMRNTrainer}[family]
    if family == "rime":
        from stl_bench.methods.rime import RIMETrainer

        return RIMETrainer
    if family == "qpa":
        from stl_bench.methods.qpa import QPATrainer

        return QPATrainer
    from stl_bench.trainer import Trainer

    return Trainer


def make_trainer(cfg: RunConfig, seeds: Sequence[int], run_dir: Path, **kwargs: Any) -> Any:
    """The trainer of `cfg.algo` (same arguments as `Trainer`)."""
    return trainer_class(cfg.algo)(cfg, seeds, run_dir, **kwargs)
