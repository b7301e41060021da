"""Fixtures shared by the core tests."""
from __future__ import annotations

from pathlib import Path

import pytest

from drivefail_core.testing import make_tiny_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A tiny trainable dataset (3 drives with video), made once per test module."""
    return make_tiny_dataset(tmp_path_factory.mktemp("tiny"))
