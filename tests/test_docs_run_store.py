"""docs/run-store.md's example reproduces metrics.json from frames.parquet — run it verbatim."""
from __future__ import annotations

import re
from pathlib import Path

from drivefail_core.testing import write_synthetic_run

DOC = Path(__file__).resolve().parents[1] / "docs" / "run-store.md"


def _block_after(heading: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    section = text.split(heading, 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_reproduce_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    write_synthetic_run(tmp_path / "data", "demo", n_frames=1600, n_drives=2, seed=5)
    code = _block_after("## Reproducing `metrics.json` from `frames.parquet`")
    assert "compute_metrics(frames, run.meta) == metrics" in code
    exec(compile(code, str(DOC), "exec"), {})
    assert "removed at a 25 % budget" in capsys.readouterr().out


def test_reading_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    write_synthetic_run(tmp_path / "data", "demo", n_frames=200, n_drives=1, seed=5, with_video=True,
                        video_size=(64, 32))
    code = _block_after("## Reading runs from Python")
    exec(compile(code, str(DOC), "exec"), {})
    assert capsys.readouterr().out.startswith("demo  ")
