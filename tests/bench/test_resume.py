"""A run resumed from its checkpoint continues exactly as the uninterrupted run: same networks,
optimisers, replay, reward model, teacher accounting, B_S / B_F, RNG states and logs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stl_bench.rundir import prepare_run_dir
from stl_bench.trainer import Trainer
from tests.bench.conftest import TINY_STEPS, tiny_config
from tests.bench.runs import METAWORLD_TASK, SNAPSHOT_STEP, snapshot_dir, trained


def _assert_same(a, b, path="state"):
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.shape == b.shape, path
        assert torch.equal(a, b) or (
            a.is_floating_point() and torch.equal(a.isnan(), b.isnan()) and torch.equal(a.nan_to_num(), b.nan_to_num())
        ), path
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            _assert_same(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b), path
    else:
        assert a == b, path


@pytest.mark.parametrize("algo", ["stl-pebble"])
def test_resumed_run_equals_uninterrupted_run(algo):
    straight = trained("metaworld", METAWORLD_TASK, algo)
    resumed_dir = snapshot_dir(straight)
    resumed = Trainer(straight.cfg, straight.seeds, resumed_dir, device="cpu", tensorboard=False, resume=True)
    assert resumed.step == SNAPSHOT_STEP
    resumed.train()
    resumed.close()
    assert resumed.step == TINY_STEPS
    a, b = straight.state_dict(), resumed.state_dict()
    a.pop("git_commit"), b.pop("git_commit")
    _assert_same(a, b)
    for seed in straight.seeds:
        log = f"seed{seed}/metrics.jsonl"
        assert (straight.run_dir / log).read_text() == (resumed_dir / log).read_text()


def test_checkpoint_from_another_configuration_is_refused(tmp_path):
    straight = trained("metaworld", METAWORLD_TASK, "stl-pebble")
    import dataclasses
    import shutil

    shutil.copy(straight.checkpoint_file, tmp_path / straight.checkpoint_file.name)
    other = dataclasses.replace(straight.cfg, mistake=0.2)
    with pytest.raises(ValueError, match="different configuration"):
        Trainer(other, straight.seeds, tmp_path, device="cpu", tensorboard=False, resume=True)


def test_envs_in_a_worker_process_train_the_same_run(tmp_path):
    """With `env_workers` the environments step in another process while the update runs: the run
    is the same as with in-process environments."""
    cfg = tiny_config("metaworld", METAWORLD_TASK, "stl-pebble", steps=SNAPSHOT_STEP)
    states = []
    for workers in (0, 1):
        run_dir = tmp_path / f"workers{workers}"
        prepare_run_dir(run_dir, cfg, (0, 1), resume=False)
        trainer = Trainer(cfg, (0, 1), run_dir, device="cpu", tensorboard=False, env_workers=workers)
        trainer.train()
        state = trainer.state_dict()
        trainer.close()
        state.pop("git_commit")
        states.append(state)
    _assert_same(*states)
