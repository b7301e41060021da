"""docs/architecture.md names every module with its one job: a module missing from it fails."""
from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("drivefail_core", "drivefail_app", "app_pages")


def _modules() -> list[str]:
    out = []
    for pkg in PACKAGES:
        for p in sorted((REPO / pkg).rglob("*.py")):
            rel = p.relative_to(REPO).as_posix()
            if "__pycache__" in rel:
                continue
            # a package is named by its folder (`drivefail_core/training/`)
            out.append(rel[: -len("__init__.py")] if p.name == "__init__.py" else rel)
    return out


def test_every_module_is_in_architecture_md():
    doc = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    named = set(re.findall(r"`([^`\s]+)`", doc))
    missing = [m for m in _modules() if m not in named]
    assert not missing, f"docs/architecture.md does not list: {', '.join(missing)}"


def test_architecture_md_names_no_module_that_is_gone():
    doc = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    named = {n for n in re.findall(r"`([^`\s]+)`", doc)
             if n.startswith(tuple(f"{p}/" for p in PACKAGES))}
    gone = sorted(n for n in named if not (REPO / n).exists())
    assert not gone, f"docs/architecture.md lists modules that do not exist: {', '.join(gone)}"
