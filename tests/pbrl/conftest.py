"""The pbrl tests use tiny tensors: one intra-op thread is faster than several on a shared CPU
(thread hand-off dominates), and it is restored after each test."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def single_torch_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
