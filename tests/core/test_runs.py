"""The run store: write atomically (also when killed), read + validate, list; synthetic runs."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivefail_core import (
    DrivefailError, compute_metrics, failure_flags, failure_reduction, horizon_flags, list_runs,
    open_run, warning_metrics, write_run,
)
from drivefail_core.constants import GRID_T_A_DEG, GRID_T_S_KMH
from drivefail_core.runs import BUDGETS, hazard_column
from drivefail_core.testing import frame_marker, synthetic_frames, synthetic_heads, write_synthetic_run

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def small():
    """A small synthetic table (3 drives) and its run.json settings."""
    frames = synthetic_frames(600, n_drives=3, seed=1, grid=False)
    meta = {"source": "test", "mc_passes": 5, "hazard_heads": synthetic_heads(grid=False)}
    return frames, meta


def test_hazard_column_names():
    assert hazard_column(5, 2) == "hazard_ta5_ts2"
    assert hazard_column(10.0, 5.0) == "hazard_ta10_ts5"
    assert hazard_column(2.5, 1.5) == "hazard_ta2p5_ts1p5"


# --- synthetic runs are valid runs ------------------------------------------------------------

def test_synthetic_frames_are_plausible_and_deterministic():
    df = synthetic_frames(4000, n_drives=2, seed=3)
    assert df.equals(synthetic_frames(4000, n_drives=2, seed=3))
    assert not df.equals(synthetic_frames(4000, n_drives=2, seed=4))
    assert df["drive_id"].nunique() == 2 and len(df) == 4000
    assert df["lat"].between(59.9, 60.4).all() and df["lon"].between(24.5, 25.4).all()
    assert (df.groupby("drive_id")["t"].diff().dropna() == 0.25).all()
    heads = synthetic_heads()
    assert {h["kind"] for h in heads} == {"paper", "grid"} and len(heads) == len(GRID_T_A_DEG) * len(GRID_T_S_KMH)
    assert all(h["column"] in df for h in heads)
    assert {"scene_weather", "scene_traffic", "scene_curvature_1pm"} <= set(df.columns)
    m = compute_metrics(df, {"hazard_heads": heads})
    by = {(t["t_a"], t["t_s"]): t for t in m["thresholds"]}
    tight, loose = by[(5.0, 2.0)], by[(10.0, 5.0)]
    assert 0.02 < loose["failure_rate"] < tight["failure_rate"] < 0.5
    i25 = BUDGETS.index(0.25)
    for th in (tight, loose):
        r = th["reduction"]
        # the heads rise before failures: better than MC dropout, which beats random, below oracle
        assert r["oracle"][i25] > r["learned"][i25] > r["mc_dropout"][i25] > r["random"][i25]
        assert th["warning"]["2"]["auroc"] > 0.6


def test_write_synthetic_run_with_video(tmp_path):
    run = write_synthetic_run(tmp_path, "vid", n_frames=120, n_drives=2, with_video=True,
                              video_size=(64, 48))
    assert (run.path / "media" / "sim-0001.mp4").is_file()
    assert set(run.frames["video"]) == {"media/sim-0001.mp4", "media/sim-0002.mp4"}
    frames = run.read_frames("sim-0002", [0, 7, 30])
    assert frames.shape == (3, 48, 64, 3) and frames.dtype == np.uint8
    marker = frames[:, 4:14, 4:14].mean(axis=(1, 2, 3))
    np.testing.assert_allclose(marker, [frame_marker(i) for i in (0, 7, 30)], atol=6)
    assert run.read_frames("sim-0001", [1], size=(32, 24)).shape == (1, 24, 32, 3)
    with pytest.raises(DrivefailError, match="no-such-drive"):
        run.read_frames("no-such-drive", [0])


# --- write / open / reproduce -------------------------------------------------------------------

def test_write_then_open(tmp_path, small):
    frames, meta = small
    path = write_run(tmp_path, "r1", frames, meta)
    assert path == tmp_path / "runs" / "r1"
    assert sorted(p.name for p in path.iterdir()) == ["frames", "metrics.json", "run.json"]
    assert [p.name for p in (path / "frames").iterdir()] == ["part-00000-00000.parquet"]
    run = open_run("r1", data_root=tmp_path)
    assert run.run_id == "r1" and run.path == path
    for key in ("created", "drivefail_version", "splits", "config"):
        assert key in run.meta
    assert run.meta["fps"] == 4 and run.meta["horizon"] == 8 and run.meta["mc_passes"] == 5
    assert [h["column"] for h in run.hazard_heads] == [h["column"] for h in meta["hazard_heads"]]
    pd.testing.assert_frame_equal(run.frames, frames)
    assert open_run(path).run_id == "r1"  # by folder


def test_metrics_json_layout_and_reproducible(tmp_path, small):
    frames, meta = small
    run = open_run(write_run(tmp_path, "r1", frames, meta))
    m = run.metrics
    assert m["budgets"] == [round(0.05 * i, 2) for i in range(21)]
    assert m["n_frames"] == 600 and m["n_drives"] == 3
    assert m["mae"]["speed_ms"] == pytest.approx(m["mae"]["speed_kmh"] / 3.6)
    assert compute_metrics(run.frames, run.meta) == m  # one function, the file can't disagree
    assert len(m["thresholds"]) == 3
    for th, head in zip(m["thresholds"], run.hazard_heads):
        assert (th["t_a"], th["t_s"], th["column"]) == (head["t_a"], head["t_s"], head["column"])
        for curve in list(th["reduction"].values()) + list(th["safety_gain"].values()):
            assert len(curve) == len(m["budgets"])
        assert th["reduction"]["random"] == m["budgets"] == th["reduction"]["regular_interval"]
        g = failure_flags(frames["steer_deg"], frames["steer_pred_deg"], frames["speed_kmh"],
                          frames["speed_pred_kmh"], head["t_a"], head["t_s"])
        assert th["n_failures"] == g.sum() and th["failure_rate"] == pytest.approx(g.mean())
        np.testing.assert_allclose(th["reduction"]["oracle"], failure_reduction(g, g, BUDGETS))
        # warning labels are cut at each drive's end
        labels = horizon_flags(g, m=12, segment=frames["drive_id"])
        w = warning_metrics(frames[head["column"]], labels)
        assert th["warning"]["3"] == pytest.approx(w)
        assert set(th["warning"]) == {"1", "2", "3"}
        # the evidence beyond the paper (tests/core/test_events.py checks every value)
        baselines = ["steer_rate", "steer_mag", "speed_change", "persistence"]
        assert list(th["reduction"]) == ["learned", "mc_dropout", "regular_interval", "random",
                                         "oracle", *baselines]
        assert list(th["safety_gain"]) == ["learned", "mc_dropout", *baselines]
        assert {"onset_reduction", "events", "intervals"} <= set(th)
    assert m["evidence"]["bootstrap"] == {"n_boot": 200, "seed": 0, "level": 0.95,
                                          "cluster": "drive", "budgets": m["budgets"]}


def test_metrics_null_where_undefined(small):
    frames, meta = small
    perfect = frames.assign(steer_pred_deg=frames["steer_deg"], speed_pred_kmh=frames["speed_kmh"])
    m = compute_metrics(perfect, meta)
    json.dumps(m, allow_nan=False)  # strict JSON
    th = m["thresholds"][0]
    assert th["n_failures"] == 0 and th["failure_rate"] == 0.0
    assert all(v is None for v in th["reduction"]["learned"])
    assert th["warning"]["2"]["auroc"] is None and th["warning"]["2"]["recall"] is None


def test_rewrite_replaces_and_leaves_nothing_behind(tmp_path, small):
    frames, meta = small
    write_run(tmp_path, "r1", frames, meta)
    write_run(tmp_path, "r1", frames.iloc[:400], {**meta, "source": "second"})
    run = open_run("r1", data_root=tmp_path)
    assert run.meta["source"] == "second" and len(run.frames) == 400
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["r1"]


def test_rewrite_fallback_without_atomic_swap(tmp_path, small, monkeypatch):
    from drivefail_core import runs

    frames, meta = small
    write_run(tmp_path, "r1", frames, meta)
    monkeypatch.setattr(runs.atomic, "_exchange", lambda a, b: False)
    write_run(tmp_path, "r1", frames.iloc[:300], {**meta, "source": "second"})
    assert open_run("r1", data_root=tmp_path).meta["source"] == "second"
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["r1"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="renameat2 is Linux's")
def test_linux_replaces_in_one_step(tmp_path, small, monkeypatch):
    from drivefail_core import runs

    frames, meta = small
    write_run(tmp_path, "r1", frames, meta)

    def no_rename(*args):
        raise AssertionError("a replace must not need os.rename on Linux")

    monkeypatch.setattr(runs.os, "rename", no_rename)
    write_run(tmp_path, "r1", frames.iloc[:250], meta)
    assert len(open_run("r1", data_root=tmp_path).frames) == 250


def test_media_is_copied_and_checked(tmp_path, small):
    frames, meta = small
    video = tmp_path / "src.mp4"
    video.write_bytes(b"not really a video")
    with_video = frames.assign(video="media/all.mp4", video_frame=frames["frame"])
    run = open_run(write_run(tmp_path, "m", with_video, meta, media={"media/all.mp4": video}))
    assert (run.path / "media" / "all.mp4").read_bytes() == b"not really a video"
    with pytest.raises(DrivefailError, match="media/all.mp4.*not in the run's media"):
        write_run(tmp_path, "m2", with_video, meta)
    with pytest.raises(DrivefailError, match="not found"):
        write_run(tmp_path, "m2", with_video, meta, media={"media/all.mp4": tmp_path / "nope.mp4"})
    with pytest.raises(DrivefailError, match="inside the run"):
        write_run(tmp_path, "m2", frames, meta, media={"../escape.mp4": video})


# --- validation on write ------------------------------------------------------------------------

def _broken(frames, kind):
    f = frames.copy()
    if kind == "missing":
        return f.drop(columns="speed_pred_kmh"), "missing column.*speed_pred_kmh"
    if kind == "head":
        return f.drop(columns="hazard_ta7_ts3"), "missing column.*hazard_ta7_ts3"
    if kind == "nan":
        f.loc[17, "steer_deg"] = np.nan
        return f, "column steer_deg.*finite.*row 17"
    if kind == "inf":
        f.loc[5, "mc_score"] = np.inf
        return f, "column mc_score.*finite.*row 5"
    if kind == "prob":
        f.loc[9, "hazard_ta5_ts2"] = 1.5
        return f, "hazard_ta5_ts2.*probabilities.*row 9"
    if kind == "text":
        f["t"] = f["t"].astype(str)
        return f, "column t: expected numbers"
    if kind == "split":
        return pd.concat([f.iloc[:100], f.iloc[300:], f.iloc[100:300]], ignore_index=True), "split"
    if kind == "time":
        f.loc[50, "t"] = f.loc[49, "t"]
        return f, "strictly increasing.*row 50"
    if kind == "video_frame":
        f["video"] = "media/x.mp4"
        f["video_frame"] = -1
        return f, "video_frame.*row 0"
    if kind == "two_videos":
        f["video"] = np.where(np.arange(len(f)) % 2, "media/a.mp4", "media/b.mp4")
        f["video_frame"] = f["frame"]
        return f, "more than one video"
    if kind == "empty":
        return f.iloc[:0], "no rows"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["missing", "head", "nan", "inf", "prob", "text", "split", "time",
                                  "video_frame", "two_videos", "empty"])
def test_write_rejects_bad_frames(tmp_path, small, kind):
    frames, meta = small
    bad, message = _broken(frames, kind)
    with pytest.raises(DrivefailError, match=message):
        write_run(tmp_path, "bad", bad, meta)
    assert not (tmp_path / "runs" / "bad").exists()


@pytest.mark.parametrize("run_id", ["", ".hidden", "a/b", "x" * 200, "sp ace"])
def test_write_rejects_bad_run_ids(tmp_path, small, run_id):
    with pytest.raises(DrivefailError, match="run id"):
        write_run(tmp_path, run_id, *small)


def test_write_rejects_bad_heads(tmp_path, small):
    frames, _ = small
    with pytest.raises(DrivefailError, match="hazard_heads"):
        write_run(tmp_path, "x", frames, {})
    with pytest.raises(DrivefailError, match=r"hazard_heads\[0\]"):
        write_run(tmp_path, "x", frames, {"hazard_heads": [{"column": "hazard_ta5_ts2", "t_a": 5}]})
    with pytest.raises(DrivefailError, match="twice"):
        write_run(tmp_path, "x", frames, {"hazard_heads": [{"column": "hazard_ta5_ts2", "t_a": 5, "t_s": 2}] * 2})
    # a head without kind: "paper" for the paper's thresholds, "grid" otherwise
    heads = [{"column": "hazard_ta5_ts2", "t_a": 5, "t_s": 2}, {"column": "hazard_ta7_ts3", "t_a": 6, "t_s": 3}]
    run = open_run(write_run(tmp_path, "x", frames, {"hazard_heads": heads}))
    assert [h["kind"] for h in run.hazard_heads] == ["paper", "grid"]
    assert [t["kind"] for t in run.metrics["thresholds"]] == ["paper", "grid"]


# --- validation on read ---------------------------------------------------------------------------

@pytest.fixture
def stored(tmp_path, small):
    return write_run(tmp_path, "r1", *small)


def test_open_missing_and_bad_files(tmp_path, stored):
    (stored / "metrics.json").write_text("{not json")
    with pytest.raises(DrivefailError, match=r"metrics\.json.*not readable JSON"):
        open_run("r1", data_root=tmp_path)
    (stored / "metrics.json").unlink()
    with pytest.raises(DrivefailError, match=r"metrics\.json.*missing"):
        open_run("r1", data_root=tmp_path)
    (stored / "run.json").write_text("[1, 2]")
    with pytest.raises(DrivefailError, match=r"run\.json.*JSON object"):
        open_run("r1", data_root=tmp_path)
    with pytest.raises(DrivefailError, match="'nope' not found.*runs: r1"):
        open_run("nope", data_root=tmp_path)
    with pytest.raises(DrivefailError, match="not found"):
        open_run(tmp_path / "no" / "such")


def _as_single_file(run_path: Path) -> Path:
    """Rewrite a run in the layout of runs written before the partitioned one."""
    import shutil

    frames = open_run(run_path).frames
    shutil.rmtree(run_path / "frames")
    frames.to_parquet(run_path / "frames.parquet")
    return run_path / "frames.parquet"


@pytest.mark.parametrize("layout", ["partitioned", "single file"])
def test_open_rejects_missing_columns(tmp_path, stored, layout):
    if layout == "single file":
        p, name = _as_single_file(stored), r"frames\.parquet"
    else:
        p, name = stored / "frames" / "part-00000-00000.parquet", r"frames/part-00000-00000\.parquet"
    frames = pd.read_parquet(p)
    frames.drop(columns="hazard_ta10_ts5").to_parquet(p)
    with pytest.raises(DrivefailError, match=name + r".*hazard_ta10_ts5.*hazard_heads"):
        open_run("r1", data_root=tmp_path)
    frames.drop(columns="lat").to_parquet(p)
    with pytest.raises(DrivefailError, match=name + r".*missing column.*lat"):
        open_run("r1", data_root=tmp_path)
    p.write_bytes(b"garbage")
    with pytest.raises(DrivefailError, match=name + r".*Parquet"):
        open_run("r1", data_root=tmp_path)


def test_a_run_written_as_one_frames_parquet_still_opens(tmp_path, stored, small):
    """Runs written before the partitioned layout: the same frames, metrics and reads."""
    _as_single_file(stored)
    run = open_run("r1", data_root=tmp_path)
    assert run.frame_files == [stored / "frames.parquet"] and run.n_frames == len(small[0])
    pd.testing.assert_frame_equal(run.frames, small[0])
    assert compute_metrics(run.frames, run.meta) == run.metrics
    t = run.read_columns(["drive_id", "t"], ["sim-0002"]).to_pandas()
    want = small[0].loc[small[0]["drive_id"] == "sim-0002", ["drive_id", "t"]]
    pd.testing.assert_frame_equal(t, want.reset_index(drop=True))


def test_frames_are_parted_by_whole_drives_with_statistics(tmp_path, small, monkeypatch):
    """Files never split a drive, sort in row order, and their row groups carry drive_id
    statistics, so a read of one drive skips the others' row groups."""
    import pyarrow.parquet as pq

    from drivefail_core import runs

    frames, meta = small
    monkeypatch.setattr(runs, "FRAME_PART_ROWS", 250)  # 3 drives of 200: one file each
    monkeypatch.setattr(runs, "FRAME_ROW_GROUP_ROWS", 50)
    run = open_run(write_run(tmp_path, "parts", frames, meta))
    assert [p.name for p in run.frame_files] == [f"part-00000-{k:05d}.parquet" for k in range(3)]
    for p, drive in zip(run.frame_files, ["sim-0001", "sim-0002", "sim-0003"]):
        md = pq.read_metadata(p)
        assert md.num_row_groups == 4
        col = md.schema.names.index("drive_id")
        stats = [md.row_group(i).column(col).statistics for i in range(md.num_row_groups)]
        assert all(s.has_min_max and s.min == s.max == drive for s in stats)
    pd.testing.assert_frame_equal(run.frames, frames)
    assert compute_metrics(run.frames, run.meta) == run.metrics
    one = run.read_columns(["t", "hazard_ta7_ts3"], ["sim-0003"])
    assert one.column_names == ["t", "hazard_ta7_ts3"] and one.num_rows == 200
    np.testing.assert_array_equal(one["t"].to_numpy(),
                                  frames.loc[frames["drive_id"] == "sim-0003", "t"].to_numpy())
    with pytest.raises(DrivefailError, match=r"frames.*no column.*nope"):
        run.read_columns(["nope"])


def test_open_rejects_run_json_without_heads(tmp_path, stored):
    meta = json.loads((stored / "run.json").read_text())
    del meta["hazard_heads"]
    (stored / "run.json").write_text(json.dumps(meta))
    with pytest.raises(DrivefailError, match=r"run\.json.*hazard_heads"):
        open_run("r1", data_root=tmp_path)


# --- listing ------------------------------------------------------------------------------------------

def test_list_runs_skips_temps_and_reports_broken(tmp_path, small):
    assert list_runs(tmp_path) == []
    write_run(tmp_path, "a", *small)
    write_run(tmp_path, "b", small[0].iloc[:300], small[1])
    (tmp_path / "runs" / ".tmp-c-123-abc").mkdir()
    (tmp_path / "runs" / "broken").mkdir()
    (tmp_path / "runs" / "broken" / "run.json").write_text("{")
    infos = list_runs(tmp_path)
    assert [i.run_id for i in infos if i.ok] == ["b", "a"]  # newest first
    assert {i.run_id for i in infos} == {"a", "b", "broken"}
    broken = next(i for i in infos if i.run_id == "broken")
    assert "not readable JSON" in broken.error and broken.summary_line().startswith("broken  BROKEN:")
    line = next(i for i in infos if i.run_id == "b").summary_line()
    assert "300 frames" in line and "2 drives" in line and "source=test" in line
    assert "MAE" in line and "[5°, 2 km/h]" in line


# --- killed writers ----------------------------------------------------------------------------------

WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from drivefail_core import runs
    from drivefail_core.testing import synthetic_frames, synthetic_heads

    root, stage, ready = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])

    def hang(*args, **kwargs):
        ready.write_text("ready")
        time.sleep(120)

    if stage == "files":          # killed while the new version is being written
        real = runs._dump_json
        def dump(obj, path):
            real(obj, path)
            if path.name == "run.json":
                hang()
        runs._dump_json = dump
    else:                         # killed between the two renames of the portable swap
        runs.atomic._exchange = lambda a, b: False
        real_rename = runs.os.rename
        def rename(src, dst):
            real_rename(src, dst)
            if Path(dst).name.startswith(runs.OLD_PREFIX):
                hang()
        runs.os.rename = rename
    frames = synthetic_frames(800, n_drives=2, seed=9, grid=False)
    runs.write_run(root, "r1", frames, {"source": "second", "hazard_heads": synthetic_heads(False)})
""")


@pytest.mark.parametrize("stage", ["files", "renames"])
def test_killed_writer_leaves_previous_version(tmp_path, small, stage):
    frames, meta = small
    write_run(tmp_path, "r1", frames, meta)
    before = open_run("r1", data_root=tmp_path).metrics
    ready = tmp_path / "ready"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path), stage, str(ready)],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "writer never reached the kill point"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    leftovers = {p.name.split("-")[0] for p in (tmp_path / "runs").iterdir() if p.name != "r1"}
    assert leftovers == ({".tmp"} if stage == "files" else {".tmp", ".old"})
    assert (tmp_path / "runs" / "r1").exists() == (stage == "files")
    # readers see the previous version, whole
    run = open_run("r1", data_root=tmp_path)
    assert run.meta["source"] == "test" and run.metrics == before
    pd.testing.assert_frame_equal(run.frames, frames)
    assert [i.run_id for i in list_runs(tmp_path)] == ["r1"]
    # the next writer cleans up after the dead one
    write_run(tmp_path, "r1", frames.iloc[:200], meta)
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["r1"]
    assert len(open_run("r1", data_root=tmp_path).frames) == 200


def test_read_arrays_gives_what_read_columns_gives_over_many_files_and_row_groups(tmp_path,
                                                                                 monkeypatch):
    """The app's fast read (floats copied file by file into their arrays) holds the same values,
    in the same order, as the whole-table read: across files and row groups, with NaN where a
    float is missing, strings dictionary-encoded as categoricals, other columns as they are."""
    import drivefail_core.runs as runs_mod
    from drivefail_core.testing import write_synthetic_run

    monkeypatch.setattr(runs_mod, "FRAME_PART_ROWS", 700)
    monkeypatch.setattr(runs_mod, "FRAME_ROW_GROUP_ROWS", 128)
    run = write_synthetic_run(tmp_path, "parts", n_frames=3000, n_drives=6, seed=2)
    assert len(run.frame_files) > 2
    frames = run.frames.copy()
    frames.loc[frames.index[::97], "lat"] = np.nan  # missing GPS on some frames
    run = open_run(write_run(tmp_path, "parts", frames, run.meta))
    heads = [h["column"] for h in run.hazard_heads[:2]]
    columns = ["drive_id", "t", "steer_deg", "lat", "frame"] + heads
    got = run.read_arrays(columns, dictionary=True)
    table = run.read_columns(columns, dictionary=True)
    assert list(got) == columns
    for name in columns:
        want = table.column(name)
        if name == "drive_id":
            assert isinstance(got[name], pd.Categorical)
            assert list(got[name].astype(str)) == [str(v) for v in want.to_pylist()]
        else:
            np.testing.assert_array_equal(got[name], want.to_numpy())
            assert got[name].dtype == want.to_numpy().dtype
    assert np.isnan(got["lat"][::97]).all()
    with pytest.raises(DrivefailError, match="no column"):
        run.read_arrays(["t", "no_such_column"])


def test_kept_float_columns_are_mapped_and_give_the_same_values(tmp_path):
    """A float column kept in the run folder (``keep_arrays``) is read back memory-mapped and
    read-only, with the values, dtype and order Parquet gives; the other columns still come
    from Parquet. A damaged or wrong-length file, or a cache of other frames, is not used; a
    column that is not a float column of the run, or a name that is not a plain file name, is
    never written."""
    from drivefail_core import column_cache
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "kept", n_frames=2000, n_drives=4, seed=3)
    head = run.hazard_heads[0]["column"]
    columns = ["drive_id", "t", "steer_deg", head]
    want = run.read_arrays(columns, dictionary=True)
    written = run.keep_arrays({"t": want["t"], "steer_deg": want["steer_deg"], head: want[head],
                               "drive_id": np.zeros(2000), "frame": np.zeros(2000),
                               "lat": np.zeros(5), "../x": np.zeros(2000)})
    assert sorted(written) == sorted(["t", "steer_deg", head])
    assert run.keep_arrays({"t": want["t"]}) == []  # kept already: not written again
    again = open_run("kept", data_root=tmp_path)
    got = again.read_arrays(columns, dictionary=True)
    for name in ("t", "steer_deg", head):
        assert isinstance(got[name], np.memmap) and not got[name].flags.writeable
        np.testing.assert_array_equal(got[name], want[name])
        assert got[name].dtype == want[name].dtype
    assert isinstance(got["drive_id"], pd.Categorical)  # not a float: from Parquet
    key_dir = next((again.path / column_cache.CACHE_DIR).iterdir())
    assert sorted(p.name for p in key_dir.iterdir()) == sorted(f"{c}.npy" for c in written)

    # a damaged file (cut short) is not read: Parquet answers
    damaged = key_dir / "steer_deg.npy"
    damaged.write_bytes(damaged.read_bytes()[:1000])
    got = open_run("kept", data_root=tmp_path).read_arrays(["steer_deg", "t"])
    assert not isinstance(got["steer_deg"], np.memmap) and isinstance(got["t"], np.memmap)
    np.testing.assert_array_equal(got["steer_deg"], want["steer_deg"])

    # the run rewritten (a new folder: new frames); a cache of the old frames put back beside
    # it is never read, and goes at the next keep
    import shutil
    stale = tmp_path / "stale-cache"
    shutil.copytree(key_dir, stale)
    frames = again.frames.copy()
    frames["t"] = frames["t"] + 1.0
    rewritten = open_run(write_run(tmp_path, "kept", frames, again.meta))
    shutil.copytree(stale, rewritten.path / column_cache.CACHE_DIR / key_dir.name)
    got = rewritten.read_arrays(["t"])
    assert not isinstance(got["t"], np.memmap)
    np.testing.assert_array_equal(got["t"], want["t"] + 1.0)
    assert rewritten.keep_arrays(got) == ["t"]
    assert [p.name for p in (rewritten.path / column_cache.CACHE_DIR).iterdir()] != [key_dir.name]
    assert len(list((rewritten.path / column_cache.CACHE_DIR).iterdir())) == 1
    assert isinstance(open_run("kept", data_root=tmp_path).read_arrays(["t"])["t"], np.memmap)


def test_a_read_only_run_folder_keeps_nothing(tmp_path, monkeypatch):
    """Where the run folder cannot be written (a shared deployment's), keeping writes nothing
    and raises nothing; the reads still come from Parquet."""
    from drivefail_core import atomic, column_cache
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "ro", n_frames=500, n_drives=2, seed=4)
    t = run.read_arrays(["t"])["t"]

    def refuse(path, write, **kw):
        raise PermissionError(13, "Permission denied", str(path))
    monkeypatch.setattr(atomic, "write_with", refuse)
    assert run.keep_arrays({"t": t}) == []
    assert not any((run.path / column_cache.CACHE_DIR).rglob("*.npy"))
    np.testing.assert_array_equal(open_run("ro", data_root=tmp_path).read_arrays(["t"])["t"], t)


def test_kept_sorted_scores_are_mapped_and_a_file_out_of_order_is_not_used(tmp_path):
    """A column's scores in ascending order (``keep_sorted``) come back mapped; a file that is
    not in ascending order (damaged), of another length or not a float column is refused."""
    from drivefail_core import column_cache
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "sorted", n_frames=1500, n_drives=3, seed=7)
    head = run.hazard_heads[1]["column"]
    values = run.read_arrays([head])[head]
    assert run.kept_sorted(head) is None
    assert not run.keep_sorted(head, values[:10])            # not one per frame
    assert not run.keep_sorted("frame", np.sort(values))     # not a float column
    assert run.keep_sorted(head, np.sort(values))
    got = open_run("sorted", data_root=tmp_path).kept_sorted(head)
    assert isinstance(got, np.memmap)
    np.testing.assert_array_equal(got, np.sort(values))
    path = next((run.path / column_cache.CACHE_DIR).rglob(f"sorted/{head}.npy"))
    np.save(path, np.sort(values)[::-1].copy())              # the same length, out of order
    assert open_run("sorted", data_root=tmp_path).kept_sorted(head) is None


def test_kept_derived_arrays_come_back_whole_or_not_at_all(tmp_path):
    """A named set of derived arrays comes back as kept (0-d numbers too, large arrays mapped);
    a set whose last file was never written (no ``done`` mark) is not read; names that are not
    plain file names are refused."""
    from drivefail_core import column_cache
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "derived", n_frames=500, n_drives=1, seed=9)
    big = np.arange(400_000, dtype=np.int32)
    assert run.kept_derived("grid") is None
    assert run.keep_derived("grid", {"cell": big, "cell_m": np.asarray(40.0), "ok": np.asarray(True)})
    got = open_run("derived", data_root=tmp_path).kept_derived("grid")
    assert isinstance(got["cell"], np.memmap) and np.array_equal(got["cell"], big)
    assert got["cell_m"].shape == () and float(got["cell_m"]) == 40.0 and bool(got["ok"])
    assert not run.keep_derived("../grid", {"a": big}) and not run.keep_derived("g", {"../a": big})
    done = next((run.path / column_cache.CACHE_DIR).rglob("derived/grid/done"))
    done.unlink()  # as if killed before its last file
    assert open_run("derived", data_root=tmp_path).kept_derived("grid") is None
