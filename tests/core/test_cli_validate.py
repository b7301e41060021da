"""`drivefail validate` as a user runs it: a subprocess, one line out, exit 1 and no traceback
for every malformed input."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivefail_core.testing import (COMMA_FIXTURE, comma_segment, drive360_csv, native_folder, signals,
                                    udacity_challenge, udacity_sim, write_mp4)

REPO = Path(__file__).resolve().parents[2]


def validate(*args):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "drivefail_core.cli", "validate", *map(str, args)],
                          capture_output=True, text=True, timeout=120, cwd=REPO, env=env)


def assert_rejected(res, *needles):
    assert res.returncode == 1, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr and res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("drivefail: error: ")
    for needle in needles:
        assert needle in lines[0], lines[0]


def assert_accepted(res, *needles, lines=1):
    assert res.returncode == 0, res.stderr
    out = res.stdout.strip().splitlines()
    assert len(out) == lines, res.stdout
    for needle in needles:
        assert needle in res.stdout, res.stdout


# --- accepted -----------------------------------------------------------------------------------

def test_accepts_csv_with_gps_and_video(tmp_path):
    folder = native_folder(tmp_path, fps=10)
    write_mp4(folder / "video.mp4", 100)
    assert_accepted(validate(folder), "drv [native]: 40 rows, 9.75 s at 4 Hz", "GPS yes",
                    "video yes (video.mp4, 100 frames)")


def test_accepts_parquet_without_gps_with_a_missing_sample(tmp_path):
    folder = tmp_path / "p"
    folder.mkdir()
    df = signals(gps=False)
    df.loc[17, "steer_deg"] = np.nan
    df.to_parquet(folder / "signals.parquet", index=False)
    assert_accepted(validate(folder, "--format", "native"), "40 rows", "GPS no", "video no")


def test_accepts_each_chapter_of_a_drive360_csv(tmp_path):
    csv = drive360_csv(tmp_path, images=False)
    assert_accepted(validate(csv), "_chapter3 [drive360]", "_chapter7 [drive360]", lines=2)


def test_accepts_udacity_both_kinds(tmp_path):
    assert_accepted(validate(udacity_challenge(tmp_path)), "HMB_1 [udacity]", "GPS yes",
                    "frames yes")
    assert_accepted(validate(udacity_sim(tmp_path) / "driving_log.csv"), "track1 [udacity]",
                    "GPS no")


@pytest.mark.skipif(not COMMA_FIXTURE.is_dir(), reason="shared comma2k19 fixture not present")
def test_accepts_the_real_comma2k19_segment():
    (folder,) = sorted(COMMA_FIXTURE.glob("Example_1/*/40"))
    assert_accepted(validate(folder), "[comma2k19]: 240 rows, 59.75 s at 4 Hz", "GPS yes",
                    "video no")


# --- rejected -----------------------------------------------------------------------------------

HEADER = "t,steer_deg,speed_kmh\n"
BAD_CSV = {
    "empty": ("", "empty file"),
    "garbage": ("\x00\x01\x02 \ufffd\ufffd garbage ;;; \n" * 20, "missing column"),
    "missing-column": ("t,steer_deg\n0,1\n1,2\n", "missing column(s) 'speed_kmh'"),
    "duplicate-column": ("t,steer_deg,speed_kmh,t\n0,1,2,0\n1,1,2,1\n", "duplicate column(s) 't'"),
    "text-in-numeric": (HEADER + "0,1,2\n0.5,hard left,2\n", "'steer_deg' must be numeric, but line 3"),
    "time-backwards": (HEADER + "0,1,2\n1,1,2\n0.5,1,2\n", "time goes backwards at line 4"),
    "time-repeats": (HEADER + "0,1,2\n1,1,2\n1,1,2\n", "time repeats at line 4"),
    "long-nan-gap": (HEADER + "".join(f"{i / 10},{'' if 5 <= i < 25 else 1},3\n" for i in range(40)),
                     "'steer_deg' is empty at lines 7-26: no value for 2.10 s (t = 0.4 s to 2.5 s)"),
    "out-of-range": (HEADER + "0,1,2\n0.5,900,2\n", "'steer_deg' is 900 at line 3; expected -720 to 720"),
    "infinite": (HEADER + "0,1,2\n0.5,1,-inf\n", "'speed_kmh' is -inf at line 3; expected a finite"),
    "single-row": (HEADER + "0,1,2\n", "only one row"),
    "bad-gps": ("t,steer_deg,speed_kmh,lat,lon\n0,1,2,47,8\n0.5,1,2,95,8\n", "'lat' is 95 at line 3"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_rejects_malformed_signals(tmp_path, case):
    text, needle = BAD_CSV[case]
    folder = tmp_path / case
    folder.mkdir()
    (folder / "signals.csv").write_text(text)
    assert_rejected(validate(folder), str(folder / "signals.csv"), needle)


def test_rejects_corrupt_video(tmp_path):
    folder = native_folder(tmp_path)
    (folder / "video.mp4").write_bytes(os.urandom(4096))
    assert_rejected(validate(folder), "video.mp4", "not a readable video")


def test_rejects_missing_path_and_unknown_format(tmp_path):
    assert_rejected(validate(tmp_path / "no-such-drive"), "no-such-drive", "no such file")
    (tmp_path / "readme.txt").write_text("hi")
    assert_rejected(validate(tmp_path / "readme.txt"), "readme.txt", "unknown drive format")
    assert_rejected(validate(tmp_path), "unknown drive format")


def test_rejects_garbage_parquet(tmp_path):
    (tmp_path / "x.parquet").write_bytes(b"\x00" * 100)
    assert_rejected(validate(tmp_path / "x.parquet"), "x.parquet", "not a readable Parquet")


def test_rejects_malformed_drive360(tmp_path):
    csv = drive360_csv(tmp_path, chapters=(1,), images=False)
    df = pd.read_csv(csv).astype({"canSpeed": object})
    df.loc[3, "canSpeed"] = "slow"
    df.to_csv(csv, index=False)
    assert_rejected(validate(csv), "drive360_train.csv", "'canSpeed'", "line 5", "'slow'")
    df.drop(columns="canSpeed").to_csv(tmp_path / "d.csv", index=False)
    assert_rejected(validate(tmp_path / "d.csv", "--format", "drive360"), "d.csv", "'canSpeed'")


def test_rejects_malformed_comma2k19(tmp_path):
    folder = comma_segment(tmp_path)
    (folder / "processed_log/CAN/steering_angle/t").write_bytes(b"\x93NUMPY broken")
    assert_rejected(validate(folder), "steering_angle/t", "not a numpy array")


def test_rejects_malformed_udacity(tmp_path):
    folder = udacity_challenge(tmp_path, images=False)
    df = pd.read_csv(folder / "interpolated.csv")
    df.loc[df.frame_id == "center_camera", "timestamp"] = df["timestamp"].iloc[0]
    df.to_csv(folder / "interpolated.csv", index=False)
    assert_rejected(validate(folder), "interpolated.csv", "time repeats")
    sim = udacity_sim(tmp_path)
    (sim / "driving_log.csv").write_text("a,b\n1,2\n")
    assert_rejected(validate(sim, "--format", "udacity"), "driving_log.csv", "2 column(s)")


def test_rejects_bad_dataset_member_id_in_json(tmp_path):
    folder = native_folder(tmp_path, drive_id="x")
    (folder / "drive.json").write_text(json.dumps({"video": "missing.mp4"}))
    assert_rejected(validate(folder), "drive.json", "missing.mp4")
