"""Loaders for the four formats, each on fixtures written here in that exact layout, plus
frames, detection, datasets and the real comma2k19 segment."""
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from drivefail_core import load_dataset as public_load_dataset, load_drive as public_load_drive
from drivefail_core.errors import DrivefailError
from drivefail_core.frames import probe_video, read_video_frames
from drivefail_core.sources import (detect_format, load_dataset, load_drive, load_drives,
                                    summarize_drive)
from drivefail_core.sources.native import write_native_drive
from drivefail_core.testing import (BITS, COMMA_FIXTURE, H, W, coded_frame, comma_segment, decode,
                                    drive360_csv, native_folder, signals, udacity_challenge,
                                    udacity_sim, save_array, write_image, write_mp4)


# --- helpers --------------------------------------------------------------------------------------


def raises(fn, *needles):
    with pytest.raises(DrivefailError) as e:
        fn()
    msg = str(e.value)
    for needle in needles:
        assert needle in msg, msg
    assert "\n" not in msg
    return msg


# --- frames -------------------------------------------------------------------------------------

def test_video_frames_sequential_and_seeking_agree(tmp_path):
    v = write_mp4(tmp_path / "v.mp4", 120)
    assert probe_video(v) == (120, 10.0, W, H)
    dense = read_video_frames(v, np.arange(10, 60))
    assert decode(dense) == list(range(10, 60))
    sparse = [119, 3, 77, 3]  # unsorted, repeated, few: seeking path
    assert decode(read_video_frames(v, sparse)) == sparse
    small = read_video_frames(v, [5, 6], size=(32, 24))
    assert small.shape == (2, 24, 32, 3) and small.dtype == np.uint8
    assert decode(small) == [5, 6]


def test_video_frames_are_rgb(tmp_path):
    v = tmp_path / "red.mp4"
    vw = cv2.VideoWriter(str(v), cv2.VideoWriter_fourcc(*"mp4v"), 10, (W, H))
    for _ in range(3):
        vw.write(np.dstack([np.zeros((H, W)), np.zeros((H, W)), np.full((H, W), 255)]).astype(np.uint8))
    vw.release()
    px = read_video_frames(v, [1])[0, H // 2, W // 2]
    assert px[0] > 200 and px[2] < 60  # BGR red in, RGB red out


def test_video_frame_past_the_end(tmp_path):
    v = write_mp4(tmp_path / "v.mp4", 20)
    raises(lambda: read_video_frames(v, [5, 25]), "v.mp4", "frame 25")
    raises(lambda: read_video_frames(v, np.arange(0, 30)), "v.mp4", "frame 20")


@pytest.mark.parametrize("content", [b"", b"not a video at all" * 100, None])
def test_corrupt_video(tmp_path, content):
    v = tmp_path / "bad.mp4"
    if content is None:  # a real file cut short: header only
        write_mp4(tmp_path / "good.mp4", 30)
        content = (tmp_path / "good.mp4").read_bytes()[:200]
    v.write_bytes(content)
    raises(lambda: probe_video(v), "bad.mp4", "not a readable video")


def test_raw_hevc_stream(tmp_path):
    av = pytest.importorskip("av")
    path = write_hevc(tmp_path / "video.hevc", 40, av)
    n, _, w, h = probe_video(path)
    assert (n, w, h) == (40, W, H)
    assert decode(read_video_frames(path, [0, 1, 17, 39])) == [0, 1, 17, 39]


def write_hevc(path, n, av, fps=20):
    c = av.open(str(path), "w", format="hevc")
    s = c.add_stream("libx265", rate=fps)
    s.width, s.height, s.pix_fmt = W, H, "yuv420p"
    s.options = {"x265-params": "log-level=none"}
    for i in range(n):
        rgb = cv2.cvtColor(coded_frame(i), cv2.COLOR_BGR2RGB)
        for p in s.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()
    return path


# --- native -------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
@pytest.mark.parametrize("gps", [True, False])
def test_native_csv_and_parquet_with_and_without_gps(tmp_path, fmt, gps):
    folder = native_folder(tmp_path, fmt=fmt, gps=gps)
    assert detect_format(folder) == "native"
    d = load_drive(folder)
    assert d.drive_id == "drv" and d.source == "native" and len(d) == 40
    assert d.has_gps is gps and not d.has_frames
    assert list(d.signals.columns) == ["t", "steer_deg", "speed_kmh", "lat", "lon"]
    assert np.allclose(d.signals["speed_kmh"], 40 + d.signals["t"])
    line = summarize_drive(d)
    assert "40 rows" in line and "9.75 s" in line and "4 Hz" in line
    assert f"GPS {'yes' if gps else 'no'}" in line and "video no" in line


def test_native_bare_signal_files(tmp_path):
    signals().to_parquet(tmp_path / "run7.parquet", index=False)
    signals().to_csv(tmp_path / "run8.csv", index=False)
    assert load_drive(tmp_path / "run7.parquet").drive_id == "run7"
    assert detect_format(tmp_path / "run8.csv") == "native"
    assert len(load_drive(tmp_path / "run8.csv")) == 40


def test_native_one_missing_sample(tmp_path):
    folder = tmp_path / "gap"
    folder.mkdir()
    text = signals(gps=False).to_csv(index=False).splitlines()
    cells = text[30].split(",")
    cells[2] = ""  # speed_kmh at t = 2.9 s
    text[30] = ",".join(cells)
    (folder / "signals.csv").write_text("\n".join(text) + "\n")
    d = load_drive(folder)
    assert not d.signals["speed_kmh"].isna().any()


def test_native_drive_json(tmp_path):
    folder = native_folder(tmp_path, drive_id="zurich-03", source="world", weather="rain")
    d = load_drive(folder)
    assert d.drive_id == "zurich-03" and d.source == "world" and d.meta["weather"] == "rain"


def test_native_video_aligned_by_time(tmp_path):
    folder = native_folder(tmp_path, fps=10)  # signals 0..9.9 s at 10 Hz
    write_mp4(folder / "video.mp4", 100, fps=10)
    d = load_drive(folder)
    assert d.video_path == folder / "video.mp4" and d.has_frames
    assert d.signals["frame"].tolist()[:4] == [0, 2, 5, 8]  # round(t * 10), half to even
    rows = [0, 4, 39]
    assert decode(d.read_frames(rows)) == [0, 10, 98]
    assert d.read_frames(size=(32, 24)).shape == (40, 24, 32, 3)
    assert "video yes" in summarize_drive(d)


def test_native_video_aligned_by_frame_column(tmp_path):
    folder = tmp_path / "byframe"
    folder.mkdir()
    df = signals(n=50, rate=5.0)  # 5 Hz signals, video at 25 fps: frame = 5 * row
    df["frame"] = np.arange(50) * 5
    df.to_csv(folder / "signals.csv", index=False)
    write_mp4(folder / "video.mp4", 250, fps=25)
    d = load_drive(folder)
    assert decode(d.read_frames([0, 1, 2, 39])) == [0, 5, 10, 245]  # nearest 5 Hz row


def test_native_video_shorter_than_signals(tmp_path):
    folder = native_folder(tmp_path)
    write_mp4(folder / "video.mp4", 40, fps=10)
    raises(lambda: load_drive(folder), "video.mp4", "40 frames", "covers 4.00 s")


def test_native_frame_column_beyond_video(tmp_path):
    folder = tmp_path / "f"
    folder.mkdir()
    df = signals(n=50)
    df["frame"] = np.arange(50)
    df.to_parquet(folder / "signals.parquet")
    write_mp4(folder / "video.mp4", 30)
    raises(lambda: load_drive(folder), "video.mp4", "30 frames", "frame 3")


def test_native_corrupt_video(tmp_path):
    folder = native_folder(tmp_path)
    (folder / "video.mp4").write_bytes(os.urandom(5000))
    raises(lambda: load_drive(folder), "video.mp4", "not a readable video")


@pytest.mark.parametrize("content,needle", [
    (b"", "empty file"),
    (b"\x00\xff\xfe garbage \x89PNG\r\n" * 50, "signals.csv"),
    (b"a,b,c\n1,2,3\n4,5,6\n", "missing column"),
    (b"t,steer_deg,speed_kmh,steer_deg\n0,1,2,3\n1,1,2,3\n", "duplicate column"),
    (b"t,steer_deg,speed_kmh\n0,1,2\n0.5,1,fast\n", "line 3"),
    (b"t,steer_deg,speed_kmh\n0,1,2\n", "only one row"),
    (b"t,steer_deg,speed_kmh\n0,1,2\n0.5,1,2\n0.5,1,2\n", "time repeats at line 4"),
    (b"t,steer_deg,speed_kmh\n0,1,2\n0.5,1,2\n0.2,1,2\n", "time goes backwards at line 4"),
    (b"t,steer_deg,speed_kmh\n0,1,2\n0.5,inf,2\n", "finite"),
    (b"t,steer_deg,speed_kmh\n0,1,2\n0.5,1,500\n", "0 to 400"),
])
def test_native_bad_signals_csv(tmp_path, content, needle):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "signals.csv").write_bytes(content)
    msg = raises(lambda: load_drive(folder), needle)
    assert "signals.csv" in msg


def test_native_garbage_parquet_and_drive_json(tmp_path):
    folder = tmp_path / "p"
    folder.mkdir()
    (folder / "signals.parquet").write_bytes(b"PAR1 this is not parquet")
    raises(lambda: load_drive(folder), "signals.parquet", "not a readable Parquet")
    folder = native_folder(tmp_path, name="j")
    (folder / "drive.json").write_text("{drive_id: oops")
    raises(lambda: load_drive(folder), "drive.json", "JSON")
    (folder / "drive.json").write_text("[1, 2]")
    raises(lambda: load_drive(folder), "drive.json", "JSON object")


def test_write_native_drive_round_trip_and_atomic_replace(tmp_path):
    v = write_mp4(tmp_path / "src.mp4", 100, fps=10)
    d1 = load_drive(write_native_drive(tmp_path / "ds" / "a", signals(), {"fps": 10}, video_src=v))
    assert d1.drive_id == "a" and decode(d1.read_frames([1])) == [2]
    assert v.exists()  # copied, not moved
    # replace it: the new content wins and nothing temporary is left beside it
    write_native_drive(tmp_path / "ds" / "a", signals(n=60, gps=False), {"source": "world"})
    d2 = load_drive(tmp_path / "ds" / "a")
    assert len(d2) == 24 and not d2.has_gps and d2.video_path is None and d2.source == "world"
    assert sorted(p.name for p in (tmp_path / "ds").iterdir()) == ["a"]
    write_native_drive(tmp_path / "ds" / "b", signals(), {"fps": 10}, video_src=v, move_video=True)
    assert not v.exists() and load_drive(tmp_path / "ds" / "b").has_frames


def test_write_native_drive_failure_leaves_previous_state(tmp_path):
    write_native_drive(tmp_path / "a", signals(), {"note": "first"})
    with pytest.raises(TypeError):
        write_native_drive(tmp_path / "a", signals(), {"bad": object()})
    assert load_drive(tmp_path / "a").meta["note"] == "first"
    assert [p.name for p in tmp_path.iterdir()] == ["a"]


# --- Drive360 -----------------------------------------------------------------------------------


def test_drive360_chapters(tmp_path):
    csv = drive360_csv(tmp_path)
    assert detect_format(csv) == "drive360"
    d = load_drive(csv, chapter=7)
    assert d.drive_id == "drive360_train_chapter7" and d.source == "drive360"
    assert len(d) == 16 and d.meta["chapter"] == 7  # 40 rows at 10 Hz = 3.9 s
    # m/s by default: canSpeed = 17 + t * 1 at 10 Hz rows -> km/h * 3.6
    assert np.allclose(d.signals["speed_kmh"], (17 + d.signals["t"]) * 3.6)
    assert np.allclose(d.signals["steer_deg"], -5 + 2.5 * d.signals["t"])
    assert d.has_gps and d.has_frames
    assert decode(d.read_frames([0, 4])) == [70, 70 + 0]  # img 0 and img 10 -> i % 10 == 0
    assert decode(d.read_frames([1])) == [72] or decode(d.read_frames([1])) == [73]
    drives = load_drives(csv)
    assert [x.meta["chapter"] for x in drives] == [3, 7]
    assert all(len(x) == 16 for x in drives)


def test_drive360_speed_unit_override_and_camera(tmp_path):
    csv = drive360_csv(tmp_path, chapters=(1,), images=False)
    d = load_drive(csv, speed_unit="kmh", camera="cameraRear")
    assert np.allclose(d.signals["speed_kmh"], 11 + d.signals["t"])
    assert not d.has_frames and "cameraRear images not found" in summarize_drive(d)
    raises(lambda: load_drive(csv, speed_unit="furlongs"), "speed_unit", "ms")
    raises(lambda: load_drive(csv, camera="cameraTop"), "cameraTop", "cameraFront")


def test_drive360_multi_chapter_needs_a_choice(tmp_path):
    csv = drive360_csv(tmp_path, images=False)
    raises(lambda: load_drive(csv), "2 chapters", "3, 7", "chapter=")
    raises(lambda: load_drive(csv, chapter=5), "no chapter 5")


def test_drive360_paths_with_leading_slash_and_data_root(tmp_path):
    csv = drive360_csv(tmp_path / "imgs", chapters=(4,))
    df = pd.read_csv(csv)
    df["cameraFront"] = "/" + df["cameraFront"]  # the starter kit joins data_dir + path
    df.to_csv(tmp_path / "elsewhere.csv", index=False)
    d = load_drive(tmp_path / "elsewhere.csv", data_root=tmp_path / "imgs")
    assert decode(d.read_frames([4])) == [40]


def test_drive360_some_images_missing(tmp_path):
    csv = drive360_csv(tmp_path, chapters=(2,))
    os.remove(tmp_path / "Sample1/2/cameraFront/img00011.jpg")
    raises(lambda: load_drive(csv), "img00011.jpg", "line 13", "not found")


def test_drive360_malformed(tmp_path):
    csv = drive360_csv(tmp_path, chapters=(2,), images=False)
    df = pd.read_csv(csv)
    df.drop(columns="chapter").to_csv(tmp_path / "nochapter.csv", index=False)
    raises(lambda: load_drive(tmp_path / "nochapter.csv", format="drive360"), "'chapter'")
    bad = df.astype({"canSteering": object})
    bad.loc[5, "canSteering"] = "n/a?"
    bad.to_csv(tmp_path / "text.csv", index=False)
    raises(lambda: load_drive(tmp_path / "text.csv"), "'canSteering'", "line 7", "numeric")
    bad = df.copy()
    bad.loc[10, "canSpeed"] = 200.0  # 720 km/h when read as m/s
    bad.to_csv(tmp_path / "fast.csv", index=False)
    raises(lambda: load_drive(tmp_path / "fast.csv"), "'canSpeed'", "m", "line 12", "0 to 400")
    (tmp_path / "header_only.csv").write_text("chapter,canSteering,canSpeed\n")
    raises(lambda: load_drive(tmp_path / "header_only.csv"), "no rows")


# --- comma2k19 ----------------------------------------------------------------------------------


def test_comma2k19_synthetic_segment(tmp_path):
    folder = comma_segment(tmp_path)
    assert detect_format(folder) == "comma2k19"
    d = load_drive(folder)
    assert d.drive_id == "deadbeef12345678_2018-07-01--10-00-00_4" and d.source == "comma2k19"
    # the first speed sample inside the steering span is at 5000.01 s
    assert len(d) == 24 and d.meta["t0"] == pytest.approx(5000.01)
    assert np.allclose(d.signals["speed_kmh"], (10.01 + d.signals["t"]) * 3.6, atol=1e-6)
    assert np.allclose(d.signals["steer_deg"], -3.5)
    assert np.allclose(d.signals["lat"], 37.7 + (d.signals["t"] + 0.01) * 1e-4, atol=1e-5)
    assert not d.has_frames


def test_comma2k19_video_aligned_through_frame_times(tmp_path):
    av = pytest.importorskip("av")
    folder = comma_segment(tmp_path)
    write_hevc(folder / "video.hevc", 120, av)
    d = load_drive(folder)
    assert d.has_frames and d.meta["fps"] == pytest.approx(20.0)
    # row k is at 5000.01 + k/4 s; frame j at 5000.005 + j/20 s -> j = round(5k + 0.1)
    assert d.signals["frame"].tolist()[:4] == [0, 5, 10, 15]
    assert decode(d.read_frames([0, 3, 23])) == [0, 15, 115]
    assert load_drive(folder, video=False).video_path is None


def test_comma2k19_corrupt_video(tmp_path):
    folder = comma_segment(tmp_path)
    (folder / "video.hevc").write_bytes(b"\x00\x00\x01garbage" * 100)
    raises(lambda: load_drive(folder), "video.hevc", "not a readable video")


def test_comma2k19_malformed(tmp_path):
    folder = comma_segment(tmp_path, gnss=False)
    os.remove(folder / "processed_log/CAN/steering_angle/value")
    raises(lambda: load_drive(folder), "steering_angle/value", "missing")
    folder = comma_segment(tmp_path / "b")
    (folder / "processed_log/CAN/speed/t").write_text("1,2,3\n")
    raises(lambda: load_drive(folder), "speed/t", "not a numpy array")
    folder = comma_segment(tmp_path / "c")
    save_array(folder / "processed_log/CAN/speed/value", np.ones((5, 1)))
    raises(lambda: load_drive(folder), "speed", "5 rows", "600")
    folder = comma_segment(tmp_path / "d")
    t = np.load(folder / "processed_log/CAN/speed/t")
    t[100] = t[99]
    save_array(folder / "processed_log/CAN/speed/t", t)
    raises(lambda: load_drive(folder), "speed/t", "index 100")
    folder = comma_segment(tmp_path / "e")
    save_array(folder / "processed_log/CAN/speed/value", np.full((600, 1), 150.0))  # 540 km/h
    raises(lambda: load_drive(folder), "'speed_kmh'", "0 to 400")


@pytest.mark.skipif(not COMMA_FIXTURE.is_dir(), reason="shared comma2k19 fixture not present")
def test_comma2k19_real_segment():
    (folder,) = sorted(COMMA_FIXTURE.glob("Example_1/*/40"))
    assert detect_format(folder) == "comma2k19"
    d = public_load_drive(folder)
    s = d.signals
    assert 58.0 <= d.duration_s <= 61.0 and len(d) == 240
    assert np.allclose(np.diff(s["t"]), 0.25)
    assert 27.0 <= s["speed_kmh"].min() <= 31.0 and 69.0 <= s["speed_kmh"].max() <= 73.0
    assert d.has_gps and not d.has_frames
    assert abs(s["lat"].mean() - 37.72) < 0.02 and abs(s["lon"].mean() + 122.47) < 0.02
    assert s["steer_deg"].abs().max() < 20
    assert not s.isna().any().any()
    line = summarize_drive(d)
    assert "240 rows" in line and "GPS yes" in line and "video no" in line


# --- Udacity ------------------------------------------------------------------------------------


def test_udacity_challenge2(tmp_path):
    folder = udacity_challenge(tmp_path)
    assert detect_format(folder) == "udacity" and detect_format(folder / "interpolated.csv") == "udacity"
    d = load_drive(folder)
    s = d.signals
    assert d.drive_id == "HMB_1" and d.source == "udacity"
    assert len(s) == 6  # 30 rows at 20 Hz: 0 .. 1.45 s
    # the three leading zero rows are skipped: t = 0 is the first live centre row
    assert np.allclose(s["steer_deg"], np.degrees(2.0 * s["t"]))  # 0.1 rad per 0.05 s
    assert np.allclose(s["speed_kmh"], (13 + 20 * s["t"]) * 3.6)
    assert np.allclose(s["lat"], 37.4) and np.allclose(s["lon"], -122.1)
    assert decode(d.read_frames([0, 1, 5])) == [3, 8, 28]


def test_udacity_challenge2_other_camera_and_malformed(tmp_path):
    folder = udacity_challenge(tmp_path, images=False)
    d = load_drive(folder, camera="left")
    assert not d.has_frames and "images not found" in d.meta["frames_note"]
    raises(lambda: load_drive(folder, camera="roof"), "roof_camera", "center_camera")
    df = pd.read_csv(folder / "interpolated.csv")
    df.drop(columns="angle").to_csv(folder / "interpolated.csv", index=False)
    raises(lambda: load_drive(folder, format="udacity"), "interpolated.csv", "'angle'")
    df.loc[df.frame_id == "center_camera", ["angle", "speed", "torque", "lat", "long"]] = 0.0
    df.to_csv(folder / "interpolated.csv", index=False)
    raises(lambda: load_drive(folder), "every center_camera row is zero")


@pytest.mark.parametrize("header", [False, True])
def test_udacity_simulator(tmp_path, header):
    folder = udacity_sim(tmp_path, header=header)
    assert detect_format(folder / "driving_log.csv") == "udacity"
    d = load_drive(folder)
    s = d.signals
    assert d.drive_id == "track1" and len(s) == 16 and not d.has_gps
    assert np.allclose(s["steer_deg"], 25 * (0.2 * s["t"] - 0.4), atol=1e-3)
    assert np.allclose(s["speed_kmh"], (10 + s["t"]) * 1.609344, atol=1e-3)
    assert decode(d.read_frames([0, 14])) == [0, 35]  # found under IMG/ beside the csv
    d2 = load_drive(folder, steer_scale_deg=1.0, rate_hz=20.0)
    assert np.allclose(d2.signals["steer_deg"], 0.4 * d2.signals["t"] - 0.4, atol=1e-3)


def test_udacity_simulator_malformed(tmp_path):
    folder = udacity_sim(tmp_path, windows=False)
    text = (folder / "driving_log.csv").read_text().splitlines()
    bad = text[:]
    bad[4] = bad[4].replace("center_2016", "center_shot")
    (folder / "driving_log.csv").write_text("\n".join(bad) + "\n")
    raises(lambda: load_drive(folder), "center_shot", "line 5", "rate_hz")
    # with a rate the time is known, but that row's image is still missing
    raises(lambda: load_drive(folder, rate_hz=10.0), "center_shot", "line 5", "not found")
    bad = [ln.rsplit(",", 1)[0] + ", quick" if i == 7 else ln for i, ln in enumerate(text)]
    (folder / "driving_log.csv").write_text("\n".join(bad) + "\n")
    raises(lambda: load_drive(folder), "'speed'", "line 8", "quick")
    (folder / "driving_log.csv").write_text("\n".join(ln.rsplit(",", 2)[0] for ln in text) + "\n")
    raises(lambda: load_drive(folder, format="udacity"), "5 column(s)", "steering")


# --- detection, errors, datasets ----------------------------------------------------------------

def test_missing_path_and_unknown_format(tmp_path):
    raises(lambda: load_drive(tmp_path / "nope"), "nope", "no such file")
    raises(lambda: load_drive(tmp_path / "nope", format="native"), "no such file")
    (tmp_path / "notes.txt").write_text("hello")
    raises(lambda: load_drive(tmp_path / "notes.txt"), "notes.txt", "unknown drive format")
    raises(lambda: load_drive(tmp_path), "unknown drive format")
    raises(lambda: load_drive(tmp_path / "notes.txt", format="kitti"), "unknown format 'kitti'; expected one of auto,")


def dataset(tmp_path, splits):
    for name in ("a", "b", "c", "d"):
        write_native_drive(tmp_path / "ds" / name, signals(n=40), {"source": "world"})
    if splits is not None:
        (tmp_path / "ds" / "splits.json").write_text(json.dumps(splits))
    return tmp_path / "ds"


def test_load_dataset(tmp_path):
    drives, splits = public_load_dataset(dataset(tmp_path, {"1": ["a", "b"], "2": ["c"], "3": ["d"]}))
    assert sorted(drives) == ["a", "b", "c", "d"] and splits == {"1": ["a", "b"], "2": ["c"], "3": ["d"]}
    assert all(len(d) == 16 for d in drives.values())


@pytest.mark.parametrize("splits,needle", [
    (None, "splits.json: missing"),
    ({"1": ["a"], "2": ["b"]}, "exactly"),
    ({"1": ["a"], "2": ["b"], "3": ["c"], "4": ["d"]}, "exactly"),
    ({"1": ["a", "b"], "2": ["b"], "3": ["c"]}, "'b' is in split '1' and '2'"),
    ({"1": ["a"], "2": ["b"], "3": ["zz"]}, "'zz'"),
    ({"1": ["a"], "2": [], "3": ["c"]}, "non-empty list"),
    ({"1": "a", "2": ["b"], "3": ["c"]}, "non-empty list"),
])
def test_load_dataset_bad_splits(tmp_path, splits, needle):
    raises(lambda: load_dataset(dataset(tmp_path, splits)), needle)


def test_load_dataset_skips_other_folders_unless_named(tmp_path):
    folder = dataset(tmp_path, {"1": ["a"], "2": ["b"], "3": ["c", "d"]})
    (folder / "models").mkdir()
    drives, _ = load_dataset(folder)
    assert sorted(drives) == ["a", "b", "c", "d"]
    os.rename(folder / "d" / "signals.parquet", folder / "d" / "sig.parquet")
    raises(lambda: load_dataset(folder), str(folder / "d"), "unknown drive format")


def test_load_dataset_duplicate_ids(tmp_path):
    folder = dataset(tmp_path, {"1": ["a"], "2": ["b"], "3": ["c"]})
    (folder / "d" / "drive.json").write_text(json.dumps({"drive_id": "a"}))
    raises(lambda: load_dataset(folder), "'a'", "unique")


def test_options_that_do_not_apply(tmp_path):
    folder = native_folder(tmp_path)
    raises(lambda: load_drive(folder, chapter=3), "chapter", "native", "drive_id")


def test_read_frames_rows_as_mask_and_images_in_threads(tmp_path):
    folder = udacity_sim(tmp_path, n=40)
    d = load_drive(folder)
    mask = np.zeros(len(d), bool)
    mask[[2, 3]] = True
    assert decode(d.read_frames(mask)) == decode(d.read_frames([2, 3]))
    # all 16 rows, images read in threads: row k is image 2.5 k (ties take the earlier sample)
    assert decode(d.read_frames()) == [int(np.floor(2.5 * k)) for k in range(len(d))]


def test_native_video_offset_and_bad_fps(tmp_path):
    folder = native_folder(tmp_path, fps=10, video_t0=-1.0)  # video started 1 s before signals
    write_mp4(folder / "video.mp4", 120, fps=10)
    assert decode(load_drive(folder).read_frames([0, 1])) == [10, 12]
    (folder / "drive.json").write_text(json.dumps({"fps": "ten"}))
    raises(lambda: load_drive(folder), "frame rate", "'ten'")
    (folder / "drive.json").write_text(json.dumps({"video_t0": "start"}))
    raises(lambda: load_drive(folder), "video_t0", "'start'")
