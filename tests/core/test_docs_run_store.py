"""docs/run-store.md's example reproduces metrics.json from frames.parquet — run it verbatim."""
from __future__ import annotations

import re
from pathlib import Path

from drivefail_core.testing import write_synthetic_run

DOC = Path(__file__).resolve().parents[2] / "docs" / "run-store.md"


def _block_after(heading: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    section = text.split(heading, 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_reproduce_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    write_synthetic_run(tmp_path / "data", "demo", n_frames=1600, n_drives=2, seed=5)
    code = _block_after("## Reproducing `metrics.json` from `frames.parquet`")
    assert "compute_metrics(frames, run.meta) == metrics" in code
    assert "fresh_onsets(g, drive)" in code  # the event metrics reproduce too
    exec(compile(code, str(DOC), "exec"), {})
    out = capsys.readouterr().out
    assert "removed at a 25 % budget" in out and "of fresh onsets warned 2 s ahead" in out


def test_every_new_metrics_key_is_documented(tmp_path):
    """docs/run-store.md names every key compute_metrics writes in a threshold entry."""
    run = write_synthetic_run(tmp_path / "data", "demo", n_frames=800, n_drives=2, seed=5, grid=False)
    text = DOC.read_text(encoding="utf-8")
    entry = run.metrics["thresholds"][0]
    keys = set(entry) | set(entry["events"]) | set(entry["intervals"]) | set(run.metrics["evidence"])
    keys |= set(entry["events"]["by_budget"]["0.25"]["learned"])
    missing = sorted(k for k in keys if f"`{k}`" not in text and f".{k}`" not in text
                     and f"`…{k}`" not in text and f"…{k}" not in text and f".{k}" not in text)
    assert not missing, missing


def test_reading_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    write_synthetic_run(tmp_path / "data", "demo", n_frames=200, n_drives=1, seed=5, with_video=True,
                        video_size=(64, 32))
    code = _block_after("## Reading runs from Python")
    exec(compile(code, str(DOC), "exec"), {})
    assert capsys.readouterr().out.startswith("demo  ")
