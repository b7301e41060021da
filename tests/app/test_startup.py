"""serve.py, the README's entry point: it serves app.py and, before it listens, imports what the
pages import (drivefail_app.startup), so that the first page opened does not wait on them."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

from drivefail_app import PAGE_FILES
from drivefail_app.startup import page_modules

REPO = Path(__file__).resolve().parents[2]


def test_page_modules_are_every_import_of_the_app_and_its_pages():
    names = page_modules()
    for path in [REPO / "app.py", *(REPO / p for p in PAGE_FILES.values())]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                assert node.module in names, (path.name, node.module)
            elif isinstance(node, ast.Import):
                assert all(a.name in names for a in node.names), path.name
    # `from drivefail_app import widgets` names a submodule: it is loaded too
    assert "drivefail_app.widgets" in names and "drivefail_core.export" in names
    assert "drivefail_app.PAGE_FILES" not in names  # a name in a package, not a module


def test_serve_py_preloads_the_pages_imports_and_serves_app_py():
    code = f"""
import json, sys
sys.path.insert(0, {str(REPO)!r})
import runpy
ns = runpy.run_path({str(REPO / "serve.py")!r})
before = "drivefail_app.widgets" in sys.modules
import asyncio
async def start():
    async with ns["lifespan"](ns["app"]):
        return sorted(m for m in sys.modules if m.startswith("drivefail"))
loaded = asyncio.run(start())
print(json.dumps({{"script": str(ns["app"].script_path), "before": before, "loaded": loaded}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                         timeout=120, check=True).stdout
    got = json.loads(out.strip().splitlines()[-1])
    assert Path(got["script"]).resolve() == REPO / "app.py"
    assert not got["before"]  # nothing of ours is imported until the server starts
    wanted = {m for m in page_modules() if m.startswith("drivefail")}
    assert wanted <= set(got["loaded"]), wanted - set(got["loaded"])
