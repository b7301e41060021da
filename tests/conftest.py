"""Shared by every test: the repository root, and the ``browser`` marker on everything under
tests/browser/ (so `-m "not browser"` is the fast loop). Test material (synthetic runs, source
fixtures, a tiny dataset) lives in :mod:`drivefail_core.testing`, not in test files."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "browser" in Path(str(item.fspath)).parts[-2:-1]:
            item.add_marker(pytest.mark.browser)


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO
