"""`drivefail split --by drive|time|area` (drivefail_core/splitting.py): equal thirds, blocks of
a recording that never share rows and sit at least the 2 s horizon apart, areas Dataset 3 has
to itself; and the blocks' checks in splits.json."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivefail_core.cli import main
from drivefail_core.constants import FPS, HORIZON_S
from drivefail_core.drive import parse_block_id
from drivefail_core.errors import BadDataError, DrivefailError
from drivefail_core.sources import load_dataset
from drivefail_core.sources.native import write_native_drive
from drivefail_core.splitting import gps_overlap, split_dataset


def lines_dataset(root: Path, n_drives: int = 6, seconds: float = 200.0) -> Path:
    """Drives east along parallel lanes 4 m apart, about 2.8 km each: the same place for
    every drive, so only an area split keeps Dataset 3's places to itself."""
    t = np.arange(0, seconds, 0.25)
    for i in range(n_drives):
        x_m = 13.9 * t if i % 2 == 0 else 13.9 * (t[-1] - t)  # half of them drive west
        df = pd.DataFrame({"t": t, "steer_deg": 5 * np.sin(t / 5 + i), "speed_kmh": 50.0,
                           "lat": 60.17 + i * 4 / 111_320, "lon": 24.9 + x_m / (111_320 * 0.4970)})
        write_native_drive(root / f"d{i}", df, {"source": "native"})
    return root


def test_by_drive_is_equal_thirds_and_seeded(tmp_path):
    ds = lines_dataset(tmp_path / "ds")
    a = split_dataset(ds, "drive", seed=0)["splits"]
    assert sorted(len(v) for v in a.values()) == [2, 2, 2]
    assert sorted(sum(a.values(), [])) == [f"d{i}" for i in range(6)]
    assert split_dataset(ds, "drive", seed=0, force=True)["splits"] == a
    others = [split_dataset(ds, "drive", seed=s, force=True)["splits"] for s in range(1, 6)]
    assert any(o != a for o in others)
    assert json.loads((ds / "splits.json").read_text()) == others[-1]


def test_by_time_cuts_a_real_recording_into_disjoint_blocks(comma):
    result = split_dataset(comma, "time", seed=3, block_s=20)
    drives, splits = load_dataset(comma)  # what every command reads back
    assert splits == result["splits"]
    spans = sorted(parse_block_id(i)[1:] for v in splits.values() for i in v)
    assert len(spans) == 3
    gaps_s = [(b0 - a1) / FPS for (_, a1), (b0, _) in zip(spans[:-1], spans[1:])]
    assert min(gaps_s) >= HORIZON_S
    lengths = {len(drives[i]) for v in splits.values() for i in v}
    assert len(lengths) == 1  # equal thirds
    (parent,) = {parse_block_id(i)[0] for v in splits.values() for i in v}
    assert 3 * lengths.pop() >= 0.8 * len(drives[parent])
    block = drives[splits["3"][0]]
    a, _ = block.meta["block_rows"]
    np.testing.assert_allclose(block.signals["steer_deg"],
                               drives[parent].signals["steer_deg"].to_numpy()[a:a + len(block)])
    assert block.signals["t"].iloc[0] == 0


def test_by_time_refuses_a_recording_too_short(tmp_path):
    ds = lines_dataset(tmp_path / "ds", n_drives=1, seconds=30)
    with pytest.raises(BadDataError, match="too short to cut into 3 blocks"):
        split_dataset(ds, "time")
    assert not (ds / "splits.json").exists()


def test_by_area_keeps_dataset_3s_places_to_itself(tmp_path):
    ds = lines_dataset(tmp_path / "ds")
    by_drive = split_dataset(ds, "drive")
    by_area = split_dataset(ds, "area", force=True)
    assert by_drive["overlap"]["share"] > 0.8  # parallel lanes 4 m apart: the same places
    assert by_area["overlap"]["share"] < 0.05
    m = by_area["minutes"]
    assert max(m.values()) - min(m.values()) < 0.1 * max(m.values())  # equal thirds of time
    drives, splits = load_dataset(ds)
    assert gps_overlap(drives, splits) == by_area["overlap"]


def test_by_area_needs_gps(comma, tmp_path):
    ds = tmp_path / "nogps"
    t = np.arange(0, 60, 0.25)
    for i in range(3):
        write_native_drive(ds / f"n{i}", pd.DataFrame({"t": t, "steer_deg": 0.0, "speed_kmh": 30.0}))
    with pytest.raises(BadDataError, match="drive 'n0' has no GPS"):
        split_dataset(ds, "area")


def test_cli_prints_the_overlap_and_keeps_a_split_it_did_not_write(tmp_path, capsys):
    ds = lines_dataset(tmp_path / "ds")
    assert main(["split", str(ds), "--by", "area", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "Dataset 3 shares" in out and "with Datasets 1 and 2" in out
    before = (ds / "splits.json").read_text()
    assert main(["split", str(ds), "--by", "drive"]) == 1
    assert "--force" in capsys.readouterr().err
    assert (ds / "splits.json").read_text() == before


@pytest.mark.parametrize("splits, words", [
    ({"1": ["d0@0-30"], "2": ["d0@20-40"], "3": ["d1"]}, "share rows of drive 'd0'"),
    ({"1": ["d0@0-300"], "2": ["d2"], "3": ["d1"]}, "block 'd0@0-300' spans rows 0-1200"),
    ({"1": ["d0@0-30"], "2": ["d0"], "3": ["d1"]}, "named whole and in blocks"),
])
def test_bad_blocks_in_splits_json(tmp_path, splits, words):
    ds = lines_dataset(tmp_path / "ds", n_drives=3)
    (ds / "splits.json").write_text(json.dumps(splits))
    with pytest.raises(DrivefailError, match=words):
        load_dataset(ds)
