"""What the app's server does once, before it accepts a browser (``serve.py``'s lifespan): it
imports what ``app.py`` and the pages import, so that the first page does not wait on them (on
this machine ~0.6–1 s of a cold first paint: pandas, pydeck, plotly, ours)."""
from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

APP_DIR = Path(__file__).resolve().parents[1]  # app.py and app_pages/


def page_modules(app_dir: Path = APP_DIR) -> list[str]:
    """The modules ``app.py`` and ``app_pages/*.py`` import (absolute imports, a submodule named
    in ``from package import name`` too), in file order."""
    names: dict[str, None] = {}
    for path in [app_dir / "app.py", *sorted((app_dir / "app_pages").glob("*.py"))]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.Import):
                names.update(dict.fromkeys(a.name for a in node.names))
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names[node.module] = None
                names.update(dict.fromkeys(f"{node.module}.{a.name}" for a in node.names
                                           if _is_submodule(node.module, a.name)))
    return list(names)


def _is_submodule(package: str, name: str) -> bool:
    try:
        return importlib.util.find_spec(f"{package}.{name}") is not None
    except ImportError:  # ``package`` is a module, not a package: ``name`` is in it
        return False


# what Streamlit itself imports on the first page and not at start-up: PIL for the page icon
# (``st.set_page_config(page_icon=…)`` of an image)
STREAMLIT_LAZY = ("PIL.Image",)


def preload(app_dir: Path = APP_DIR) -> list[str]:
    """Import :func:`page_modules` and :data:`STREAMLIT_LAZY` (and keep freed memory, as
    ``app.py`` does first); returns the modules' names."""
    from .allocator import keep_freed_memory

    keep_freed_memory()
    names = page_modules(app_dir) + list(STREAMLIT_LAZY)
    for name in names:
        importlib.import_module(name)
    return names
