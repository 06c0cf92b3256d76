"""Where the third-party assets and reference numbers are, for tests that use them."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("OSLECS_SHARED", ROOT.parent / "shared"))
ASSETS = SHARED / "assets"
REFERENCE = SHARED / "reference"


def asset(relpath: str) -> Path:
    """Path of a shared asset; skips the test with a reason when it is not there."""
    path = ASSETS / relpath
    if not path.is_file():
        pytest.skip(f"shared asset {relpath} not found under {ASSETS} (set OSLECS_SHARED)")
    return path


def reference(relpath: str) -> dict:
    """Parsed reference JSON for an asset (``relpath`` relative to assets/); skips if absent."""
    path = REFERENCE / (relpath + ".json")
    if not path.is_file():
        pytest.skip(f"reference {path} not found (set OSLECS_SHARED)")
    with open(path) as f:
        return json.load(f)
