"""Fixtures shared by the core tests."""
from __future__ import annotations

from pathlib import Path

import pytest

from drivefail_core.testing import comma_dataset, make_tiny_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A tiny trainable dataset (3 drives with video), made once per test module."""
    return make_tiny_dataset(tmp_path_factory.mktemp("tiny"))


@pytest.fixture()
def comma(tmp_path) -> Path:
    """A dataset of the real comma2k19 segment in ../shared/fixtures (no video, no splits.json)."""
    folder = comma_dataset(tmp_path / "comma")
    if folder is None:
        pytest.skip("the comma2k19 fixture segment is not on this machine")
    return folder
