"""Prediction tables of another driving model (docs/formats.md, "Prediction tables"): aligned to
the drive's 4 Hz grid like a drive's signals, and every bad table one clear error, nothing
written (docs/design.md, "Errors")."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from drivefail_core.cli import main
from drivefail_core.constants import FIRST_T
from drivefail_core.errors import BadDataError, NotFoundError
from drivefail_core.predictions import load_predictions
from drivefail_core.sources import load_dataset, load_drive_folders
from drivefail_core.testing import lagged_predictions, write_lagged_predictions


@pytest.fixture(scope="module")
def dataset(tiny):
    return load_dataset(tiny)


@pytest.fixture()
def preds(tiny, tmp_path):
    return write_lagged_predictions(tiny, tmp_path / "preds")


def _load(folder, dataset, ids=("tiny1", "tiny2")):
    drives, _ = dataset
    return load_predictions(folder, drives, list(ids))


def test_a_10_hz_table_is_interpolated_onto_the_4_hz_rows(dataset, preds):
    drives, _ = dataset
    out = _load(preds, dataset)
    d = drives["tiny1"]
    table = pd.read_csv(preds / "tiny1.csv")
    grid = d.signals["t"].to_numpy()[FIRST_T:]
    for c in ("steer_pred_deg", "speed_pred_kmh"):
        assert len(out["tiny1"][c]) == len(d) - FIRST_T
        np.testing.assert_allclose(out["tiny1"][c], np.interp(grid, table["t"], table[c]))
    # the lagged model is not the human: the import did not fall back to the signals
    assert np.abs(out["tiny1"]["steer_pred_deg"] - d.signals["steer_deg"][FIRST_T:]).max() > 1


def test_frame_tables_and_parquet_read_the_same(dataset, preds, tmp_path):
    drives, _ = dataset
    d = drives["tiny1"]
    want = _load(preds, dataset, ["tiny1"])["tiny1"]
    alt = tmp_path / "alt"
    alt.mkdir()
    pd.DataFrame({"frame": np.arange(FIRST_T, len(d)), **want}).to_parquet(alt / "tiny1.parquet")
    got = _load(alt, dataset, ["tiny1"])["tiny1"]
    for c in want:
        np.testing.assert_allclose(got[c], want[c])


def test_a_short_nan_gap_is_filled_linearly(dataset, preds):
    table = pd.read_csv(preds / "tiny1.csv")
    table.loc[20:25, "steer_pred_deg"] = np.nan  # 0.6 s at 10 Hz
    table.to_csv(preds / "tiny1.csv", index=False)
    out = _load(preds, dataset)["tiny1"]["steer_pred_deg"]
    assert np.isfinite(out).all()


def _break(preds, edit) -> None:
    table = pd.read_csv(preds / "tiny2.csv")
    table = edit(table)
    table.to_csv(preds / "tiny2.csv", index=False)


BAD = {
    "missing column": (lambda t: t.drop(columns="speed_pred_kmh"),
                       ["tiny2.csv", "missing column", "speed_pred_kmh"]),
    "no clock": (lambda t: t.drop(columns="t"), ["tiny2.csv", "'t or frame'"]),
    "wrong length": (lambda t: t.iloc[: len(t) // 2], ["tiny2.csv", "wrong length", "needs predictions from"]),
    "time outside the drive": (lambda t: pd.concat([t, pd.DataFrame(
        {"t": [t["t"].iloc[-1] + 0.5], "steer_pred_deg": [0.0], "speed_pred_kmh": [0.0]})]),
        ["tiny2.csv", "outside drive 'tiny2'", "line"]),
    "NaN run": (lambda t: t.assign(steer_pred_deg=t["steer_pred_deg"].where(
        (t.index < 30) | (t.index > 50))), ["tiny2.csv", "'steer_pred_deg' is empty at lines",
                                            "gaps up to 1 s"]),
    "text": (lambda t: t.astype({"speed_pred_kmh": object}).assign(
        speed_pred_kmh=lambda x: x["speed_pred_kmh"].where(x.index != 7, "fast")),
        ["tiny2.csv", "'speed_pred_kmh' must be numeric", "line 9", "'fast'"]),
    "infinite": (lambda t: t.assign(steer_pred_deg=t["steer_pred_deg"].where(t.index != 3, np.inf)),
                 ["tiny2.csv", "finite"]),
    "out of range": (lambda t: t.assign(speed_pred_kmh=t["speed_pred_kmh"] - 1000),
                     ["tiny2.csv", "'speed_pred_kmh'", "expected 0 to 400"]),
    "time backwards": (lambda t: t.iloc[[1, 0] + list(range(2, len(t)))],
                       ["tiny2.csv", "goes backwards", "line 3"]),
    "both clocks": (lambda t: t.assign(frame=np.arange(len(t))), ["tiny2.csv", "both 't' and 'frame'"]),
    "two times": (lambda t: t.assign(t_source=t["t"]), ["tiny2.csv", "both 't' and 't_source'"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_each_bad_table_is_one_clear_error(dataset, preds, case):
    edit, words = BAD[case]
    _break(preds, edit)
    with pytest.raises(BadDataError) as e:
        _load(preds, dataset)
    for w in words:
        assert w in str(e.value), (case, str(e.value))
    assert e.value.path is not None and e.value.path.endswith("tiny2.csv")


def test_a_fractional_frame_is_an_error(dataset, tmp_path):
    drives, _ = dataset
    n = len(drives["tiny1"])
    folder = tmp_path / "p"
    folder.mkdir()
    frame = np.arange(n, dtype=float)
    frame[10] = 10.5
    pd.DataFrame({"frame": frame, "steer_pred_deg": 0.0, "speed_pred_kmh": 30.0}).to_csv(
        folder / "tiny1.csv", index=False)
    with pytest.raises(BadDataError, match=r"'frame' is 10.5 at line 12"):
        _load(folder, dataset, ["tiny1"])


def test_missing_stray_and_doubled_tables(dataset, preds):
    (preds / "tiny2.csv").unlink()
    with pytest.raises(NotFoundError, match=r"tiny2.csv \(or .parquet\): missing"):
        _load(preds, dataset)
    write = pd.read_csv(preds / "tiny1.csv")
    write.to_csv(preds / "tiny2.csv", index=False)
    write.to_parquet(preds / "tiny2.parquet")
    with pytest.raises(BadDataError, match="two tables for drive 'tiny2'"):
        _load(preds, dataset)
    (preds / "tiny2.parquet").unlink()
    write.to_csv(preds / "tiny9.csv", index=False)
    with pytest.raises(BadDataError, match="no drive 'tiny9' in the dataset"):
        _load(preds, dataset)


def test_a_block_reads_its_recordings_table(dataset, preds):
    drives, _ = dataset
    whole = _load(preds, dataset, ["tiny1"])["tiny1"]
    block = drives["tiny1"].block(10, 40, "tiny1@2.5-10")
    got = load_predictions(preds, {**drives, block.drive_id: block}, [block.drive_id])
    np.testing.assert_allclose(got[block.drive_id]["steer_pred_deg"],
                               whole["steer_pred_deg"][10:40 - FIRST_T])
    assert len(got[block.drive_id]["steer_pred_deg"]) == 30 - FIRST_T


def test_cli_bad_table_exits_1_with_one_line_and_writes_nothing(tiny, preds, tmp_path, capsys):
    _break(preds, BAD["text"][0])
    root = tmp_path / "root"
    code = main(["--data-root", str(root), "evaluate", str(tiny), "--predictions", str(preds)])
    err = capsys.readouterr().err.strip()
    assert code == 1
    assert len(err.splitlines()) == 1 and "tiny2.csv" in err and "'fast'" in err
    assert not root.exists()


def test_cli_wants_models_or_predictions(tiny, preds, capsys):
    assert main(["evaluate", str(tiny)]) == 1
    assert "--models" in capsys.readouterr().err
    assert main(["evaluate", str(tiny), "--models", "m", "--predictions", str(preds)]) == 1
    assert "one of them" in capsys.readouterr().err
    assert main(["evaluate", str(tiny), "--predictions", str(preds), "--mc-passes", "5"]) == 1
    assert "no dropout" in capsys.readouterr().err


def test_the_example_model_is_lagged_and_smoothed(dataset):
    drives, _ = dataset
    d = drives["tiny0"]
    p = lagged_predictions(d, lag_s=1.0, smooth_s=0.25, rate_hz=4.0)
    # smoothing over one 4 Hz sample is none: the table is the human 1 s (4 rows) late
    np.testing.assert_allclose(p["steer_pred_deg"].to_numpy()[4:],
                               d.signals["steer_deg"].to_numpy()[:-4])
    assert json.dumps(list(p.columns)) == '["t", "steer_pred_deg", "speed_pred_kmh"]'


def test_a_frame_beyond_the_drive_is_outside_it(dataset, tmp_path):
    drives, _ = dataset
    n = len(drives["tiny1"])
    folder = tmp_path / "p"
    folder.mkdir()
    pd.DataFrame({"frame": np.arange(n + 1), "steer_pred_deg": 0.0, "speed_pred_kmh": 30.0}
                 ).to_parquet(folder / "tiny1.parquet")
    with pytest.raises(BadDataError, match=rf"frame {n} at row {n} is outside drive 'tiny1'"):
        _load(folder, dataset, ["tiny1"])


def test_source_clock_times_are_counted_from_the_recordings_start(comma, tmp_path):
    """A model run on the raw log stamps the log's own clock (comma2k19: seconds since boot)."""
    drives, _ = load_drive_folders(comma)  # one recording, no splits.json yet
    (d,) = drives.values()
    table = lagged_predictions(d)
    on_drive = tmp_path / "drive"
    on_source = tmp_path / "source"
    for folder, frame in ((on_drive, table),
                          (on_source, table.rename(columns={"t": "t_source"}).assign(
                              t_source=table["t"] + d.meta["t0"]))):
        folder.mkdir()
        frame.to_csv(folder / f"{d.drive_id}.csv", index=False)
    assert d.meta["t0"] > 100  # a boot clock, far from 0
    want = load_predictions(on_drive, drives, [d.drive_id])[d.drive_id]
    got = load_predictions(on_source, drives, [d.drive_id])[d.drive_id]
    for c in want:
        np.testing.assert_allclose(got[c], want[c])
    shifted = table.rename(columns={"t": "t_source"})  # forgot the clock's start: outside the drive
    shifted.to_csv(on_source / f"{d.drive_id}.csv", index=False)
    with pytest.raises(BadDataError, match="t_source = .* is outside drive"):
        load_predictions(on_source, drives, [d.drive_id])
