"""python -m drivefail_app.prepare: a run's caches made before its first session (what the
app's first opening would make and keep), mapped by the next opening; errors in one line."""
from __future__ import annotations

import subprocess
import sys

import numpy as np

from drivefail_app import prepare
from drivefail_app.analysis import EAGER
from drivefail_app.mapgrid import MAX_POINTS
from drivefail_core import atomic, column_cache
from drivefail_core.hotspots import CELLS_FILE
from drivefail_core.runs import open_run
from drivefail_core.testing import write_synthetic_run


def test_prepare_keeps_what_a_first_session_would(tmp_path, capsys):
    write_synthetic_run(tmp_path, "r", n_frames=3000, n_drives=3, seed=2)
    run = open_run("r", data_root=tmp_path)
    assert not (run.path / column_cache.CACHE_DIR).exists()
    assert prepare.main(["r", "--data-root", str(tmp_path)]) == 0
    assert capsys.readouterr().out.startswith("r: open ")
    again = open_run("r", data_root=tmp_path)
    eager = [c for c in EAGER if c != "drive_id"]  # the float columns a first page reads
    assert all(isinstance(v, np.memmap) for v in again.read_arrays(eager).values())
    for head in again.hazard_heads:  # every head, in row order and sorted
        col = head["column"]
        assert isinstance(again.read_arrays([col])[col], np.memmap)
        np.testing.assert_array_equal(again.kept_sorted(col), np.sort(run.frames[col].to_numpy()))
    derived = sorted(p.name for p in (run.path / column_cache.CACHE_DIR).rglob("derived/*"))
    assert any(n.startswith("road-paths") for n in derived)
    for m in {MAX_POINTS["pydeck", "toggle"], MAX_POINTS["pydeck", "side"]}:
        assert any(n.startswith("map-grid") and n.endswith(f"-{m}") for n in derived), derived
    assert (run.path / CELLS_FILE).is_file()


def test_prepare_says_what_is_wrong_in_one_line(tmp_path, monkeypatch, capsys):
    write_synthetic_run(tmp_path, "r", n_frames=1200, n_drives=2, seed=1)
    out = subprocess.run([sys.executable, "-m", "drivefail_app.prepare", "nope", "--data-root",
                          str(tmp_path)], capture_output=True, text=True)
    assert out.returncode == 1 and out.stderr.startswith("error: ") and "nope" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    run = open_run("r", data_root=tmp_path)

    def refuse(path, write, **kw):  # a read-only folder, as root would not see one
        raise PermissionError(13, "Permission denied", str(path))
    monkeypatch.setattr(atomic, "write_with", refuse)
    assert prepare.main(["r", "--data-root", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "could not keep" in err and len(err.splitlines()) == 1
    assert not any((run.path / column_cache.CACHE_DIR).rglob("*.npy"))
