"""Shared test set-up: one Warp kernel cache for the whole run (first compile ~30 s)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("WARP_CACHE_PATH", str(REPO_ROOT / ".warp-cache"))
