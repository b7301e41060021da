"""`drivefail runs` and `drivefail report RUN` on synthetic runs."""
from __future__ import annotations

import json
import re

import pytest

from drivefail_core.cli import main
from drivefail_core.paper import PAPER_GAIN, PAPER_GAIN_BUDGETS, format_report, run_gain
from drivefail_core.runs import open_run, write_run
from drivefail_core.testing import synthetic_frames, synthetic_heads, write_synthetic_run


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_synthetic_run(root, "demo", n_frames=3000, n_drives=3, seed=2, grid=False)
    return root


def test_runs_lists_each_run(root, capsys):
    assert main(["--data-root", str(root), "runs"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("demo  ")
    assert "3,000 frames" in out[0] and "3 drives" in out[0] and "source=synthetic" in out[0]


def test_runs_on_empty_root_says_what_to_do(tmp_path, capsys):
    assert main(["--data-root", str(tmp_path), "runs"]) == 0
    assert "drivefail demo" in capsys.readouterr().out


def test_runs_uses_env_data_root(root, capsys, monkeypatch):
    monkeypatch.setenv("DRIVEFAIL_DATA_ROOT", str(root))
    assert main(["runs"]) == 0
    assert capsys.readouterr().out.startswith("demo  ")


def test_report_shows_tables_1_and_2(root, capsys):
    assert main(["--data-root", str(root), "report", "demo"]) == 0
    out = capsys.readouterr().out
    run = open_run("demo", data_root=root)
    assert "Table 1" in out and "Table 2" in out
    table1 = {line.split("  ")[1].strip(): line.split()[-2:] for line in out.splitlines()
              if line.startswith("  ") and line.strip().startswith(("CNN+LSTM", "Paper model", "This run"))}
    assert table1["CNN+LSTM (paper)"] == ["N.A.", "4.15"]
    assert table1["Paper model"] == ["0.15", "3.66"]
    mae = run.metrics["mae"]
    assert table1["This run"] == [f"{mae['speed_ms']:.2f}", f"{mae['steer_deg']:.2f}"]
    # Table 2: one row per budget 10..40 %, ours beside the paper's for each threshold
    rows = [line.split() for line in out.splitlines() if re.match(r"^  \d\d\.0%", line)]
    assert [r[0] for r in rows] == [f"{b:.1%}" for b in PAPER_GAIN_BUDGETS]
    for i, row in enumerate(rows):
        for j, th in enumerate(((5.0, 2.0), (7.0, 3.0), (10.0, 5.0))):
            ours, paper = row[1 + 2 * j], row[2 + 2 * j]
            assert paper == f"{PAPER_GAIN[th][i]:+.1%}"
            assert ours == f"{run_gain(run.metrics, *th)[i]:+.1%}"
    assert rows[-1][-1] == "+349.9%"


def test_report_gain_is_read_from_metrics(root):
    run = open_run("demo", data_root=root)
    th = run.metrics["thresholds"][0]
    i = run.metrics["budgets"].index(0.25)
    assert run_gain(run.metrics, th["t_a"], th["t_s"])[3] == th["safety_gain"]["learned"][i]


def test_report_by_path_and_missing_heads(tmp_path, capsys):
    frames = synthetic_frames(400, n_drives=1, seed=0, grid=False)
    heads = [h for h in synthetic_heads(grid=False) if h["t_a"] != 7.0]
    path = write_run(tmp_path, "two-heads", frames.drop(columns="hazard_ta7_ts3"), {"hazard_heads": heads})
    assert main(["report", str(path)]) == 0
    out = capsys.readouterr().out
    assert "no hazard head for [7°, 3 km/h]" in out
    assert "n/a" in format_report(open_run(path))


def test_report_errors_are_one_line(root, tmp_path, capsys):
    assert main(["--data-root", str(root), "report", "nope"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nope" in err and "runs: demo" in err and "Traceback" not in err
    bad = tmp_path / "runs" / "bad"
    bad.mkdir(parents=True)
    (bad / "run.json").write_text(json.dumps({"hazard_heads": []}))
    assert main(["--data-root", str(tmp_path), "report", "bad"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "run.json" in err and "hazard_heads" in err
    assert main(["--data-root", str(tmp_path), "runs"]) == 0
    assert "bad  BROKEN:" in capsys.readouterr().out
