"""The stable public API: every documented name is importable from `drivefail_core`, and the
core never pulls in Streamlit (and keeps torch out until a pipeline name is used)."""
import subprocess
import sys

import drivefail_core


def test_every_public_name_resolves():
    for name in drivefail_core.__all__:
        assert getattr(drivefail_core, name) is not None, name


def test_import_is_light_and_streamlit_free():
    code = ("import sys, drivefail_core, drivefail_app.analysis, drivefail_app.overlays;"
            "print('streamlit' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
