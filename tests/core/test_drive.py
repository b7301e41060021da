"""make_drive: validation (each rejection names what it should) and resampling to 4 Hz."""
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings, strategies as st

from drivefail_core.drive import FPS, make_drive
from drivefail_core.errors import DrivefailError


def table(n=41, rate=10.0, **cols):
    t = np.arange(n) / rate
    df = pd.DataFrame({"t": t, "steer_deg": 10 * np.sin(t), "speed_kmh": 30 + t})
    for k, v in cols.items():
        df[k] = v
    return df


def make(df, **kw):
    return make_drive(df, drive_id="d1", source="test", file="sig.csv", **kw)


def rejects(df, *needles, **kw):
    with pytest.raises(DrivefailError) as e:
        make(df, **kw)
    msg = str(e.value)
    assert "sig.csv" in msg
    for needle in needles:
        assert needle in msg, msg
    return msg


# --- resampling ---------------------------------------------------------------------------------

def test_resamples_to_4hz_from_zero():
    d = make(table(n=41, rate=10.0))  # 0 .. 4 s
    t = d.signals["t"].to_numpy()
    assert np.allclose(t, np.arange(17) * 0.25)
    assert np.allclose(d.signals["speed_kmh"], 30 + t)  # linear signal survives exactly
    assert np.allclose(d.signals["steer_deg"], 10 * np.sin(t), atol=0.05)
    assert d.signals["lat"].isna().all() and not d.has_gps
    assert d.meta["source_rate_hz"] == pytest.approx(10.0)
    assert len(d) == 17 and d.duration_s == 4.0


def test_start_time_is_kept_in_meta_and_span_is_truncated_to_whole_steps():
    df = table(n=30, rate=10.0)
    df["t"] += 1000.0  # absolute clock, 2.9 s span
    d = make(df)
    assert d.meta["t0"] == 1000.0
    assert d.signals["t"].iloc[-1] == 2.75
    assert np.allclose(d.signals["speed_kmh"], 1030 - 1000 + d.signals["t"])


def test_irregular_rate_and_column_order():
    t = np.cumsum(np.r_[0, np.full(50, 0.07), np.full(50, 0.13)])
    df = pd.DataFrame({"speed_kmh": 2 * t + 1, "t": t, "steer_deg": -t})
    d = make(df)
    assert list(d.signals.columns[:5]) == ["t", "steer_deg", "speed_kmh", "lat", "lon"]
    assert np.allclose(d.signals["speed_kmh"], 2 * d.signals["t"] + 1)


def test_frame_image_and_categorical_scene_take_nearest_sample():
    df = table(n=21, rate=10.0, frame=np.arange(21) * 3,
               image=[f"/x/{i}.jpg" for i in range(21)],
               scene_weather=["rain" if i < 10 else "sun" for i in range(21)],
               scene_lane=np.arange(21) // 5,
               scene_curvature=np.linspace(0, 1, 21))
    s = make(df).signals
    assert s["frame"].dtype == np.int64
    assert s["frame"].tolist() == [0, 6, 15, 21, 30, 36, 45, 51, 60][: len(s)]
    assert s["image"].iloc[1] in ("/x/2.jpg", "/x/3.jpg")
    assert s["image"].iloc[4] == "/x/10.jpg"
    assert s["scene_weather"].tolist()[:2] == ["rain", "rain"] and s["scene_weather"].iloc[-1] == "sun"
    assert s["scene_lane"].dtype.kind == "i"
    assert np.allclose(s["scene_curvature"], s["t"] / 2)  # float scene: linear


def test_extra_columns_are_dropped_gps_kept():
    df = table(lat=np.linspace(47, 47.01, 41), lon=np.linspace(8, 8.01, 41), throttle=1.0)
    d = make(df)
    assert "throttle" not in d.signals.columns
    assert d.has_gps and np.allclose(d.signals["lat"], 47 + 0.01 * d.signals["t"] / 4)


def test_one_missing_sample_is_filled():
    df = table()
    df.loc[7, "speed_kmh"] = np.nan
    df.loc[0, "steer_deg"] = np.nan  # at the edge: nearest value
    s = make(df).signals
    assert not s[["steer_deg", "speed_kmh"]].isna().any().any()
    assert np.allclose(s["speed_kmh"], 30 + s["t"])


def test_gap_of_exactly_one_second_is_filled():
    df = table()
    df.loc[1:9, "speed_kmh"] = np.nan  # valid at 0.0 and 1.0 s
    assert not make(df).signals["speed_kmh"].isna().any()


def test_text_numbers_are_accepted_blanks_are_missing():
    df = table().astype({"speed_kmh": object})
    df["speed_kmh"] = [str(v) for v in df["speed_kmh"]]
    df.loc[3, "speed_kmh"] = ""
    assert not make(df).signals["speed_kmh"].isna().any()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.01, 0.6), min_size=2, max_size=60), st.floats(-5, 5))
def test_linear_signals_resample_exactly(dts, slope):
    t = np.cumsum(np.r_[0.0, dts])
    if t[-1] < 0.25:
        return
    df = pd.DataFrame({"t": t, "steer_deg": slope * t, "speed_kmh": np.full(len(t), 12.0)})
    s = make(df).signals
    assert np.allclose(np.diff(s["t"]), 1 / FPS)
    assert np.allclose(s["steer_deg"], slope * s["t"], atol=1e-9)


# --- rejections ---------------------------------------------------------------------------------

def test_missing_column():
    rejects(table().drop(columns="speed_kmh"), "missing column", "'speed_kmh'")


def test_duplicate_column():
    df = table()
    df = pd.concat([df, df[["steer_deg"]]], axis=1)
    rejects(df, "duplicate column", "'steer_deg'")


def test_text_in_numeric_column_names_column_and_row():
    df = table().astype({"speed_kmh": object})
    df.loc[5, "speed_kmh"] = "fast"
    rejects(df, "'speed_kmh'", "numeric", "row 5", "'fast'")


def test_row_label_is_used_for_file_lines():
    df = table().astype({"steer_deg": object})
    df.index = np.arange(2, 2 + len(df))
    df.loc[9, "steer_deg"] = "left"
    rejects(df, "'steer_deg'", "line 9", row_label="line")


def test_time_repeats():
    df = table()
    df.loc[4, "t"] = df.loc[3, "t"]
    rejects(df, "time repeats", "row 4", "strictly increasing")


def test_time_goes_backwards():
    df = table()
    df.loc[6, "t"] = 0.1
    rejects(df, "time goes backwards", "row 6")


def test_missing_time():
    df = table()
    df.loc[2, "t"] = np.nan
    rejects(df, "'t'", "row 2")


def test_time_jump_longer_than_a_second():
    df = table()
    df.loc[20:, "t"] += 5.0
    rejects(df, "no samples from t = 1.9 s to 7 s", "row 20")


def test_long_nan_gap_names_column_and_time():
    df = table()
    df.loc[10:25, "steer_deg"] = np.nan  # 0.9 .. 2.6 s: 1.7 s without a value
    rejects(df, "'steer_deg'", "rows 10-25", "1.70 s", "t = 0.9 s to 2.6 s")


def test_long_nan_gap_at_the_end():
    df = table()
    df.loc[25:, "speed_kmh"] = np.nan
    rejects(df, "'speed_kmh'", "rows 25-40", "t = 2.4 s to 4 s")


def test_column_all_nan():
    df = table()
    df["speed_kmh"] = np.nan
    rejects(df, "'speed_kmh'", "no values")


def test_partial_gps_with_long_gap_rejected_no_gps_accepted():
    lat = np.full(41, np.nan)
    lat[:5] = 47.0
    rejects(table(lat=lat, lon=np.full(41, 8.0)), "'lat'")
    assert not make(table(lat=np.nan, lon=np.nan)).has_gps


@pytest.mark.parametrize("col,value,expected", [
    ("steer_deg", 721.0, "-720 to 720"),
    ("steer_deg", -800.0, "-720 to 720"),
    ("speed_kmh", -1.0, "0 to 400"),
    ("speed_kmh", 401.0, "0 to 400"),
    ("lat", 91.0, "-90 to 90"),
    ("lon", -181.0, "-180 to 180"),
])
def test_out_of_range(col, value, expected):
    df = table(lat=47.0, lon=8.0)
    df.loc[12, col] = value
    rejects(df, repr(col), "row 12", expected)


@pytest.mark.parametrize("col", ["t", "steer_deg", "speed_kmh", "lat"])
def test_infinite_values(col):
    df = table(lat=47.0, lon=8.0)
    df.loc[8, col] = np.inf
    rejects(df, repr(col), "row 8", "finite")


def test_single_row():
    rejects(table(n=1), "only one row")


def test_no_rows():
    rejects(table(n=0), "no rows")


def test_span_shorter_than_one_step():
    rejects(table(n=2, rate=10.0), "spans", "0.25")


def test_bad_frame_index():
    df = table(frame=np.arange(41) * 1.0)
    df.loc[3, "frame"] = 2.5
    rejects(df, "'frame'", "row 3", "integer")


def test_not_a_dataframe():
    with pytest.raises(DrivefailError, match="table"):
        make([1, 2, 3])


def test_scene_columns_may_be_unknown():
    x = np.linspace(0, 1, 41)
    x[10:30] = np.nan  # 2 s unknown: allowed for scene attributes, stays unknown
    s = make(table(scene_gap_m=x)).signals
    assert s["scene_gap_m"].isna().sum() > 0 and s["scene_gap_m"].notna().sum() > 0
    assert np.isnan(s["scene_gap_m"].iloc[8])  # t = 2 s: nearest sample unknown
    assert s["scene_gap_m"].iloc[0] == 0.0


def test_dates_as_time_rejected():
    df = table()
    df["t"] = pd.date_range("2020-01-01", periods=len(df), freq="100ms")
    rejects(df, "'t'", "dates", "seconds")


def test_missing_image_path():
    df = table(image=[f"/x/{i}.jpg" for i in range(41)])
    df.loc[6, "image"] = None
    rejects(df, "'image'", "row 6")


def test_gps_needs_both_columns():
    rejects(table(lat=47.0), "lat without lon")
    rejects(table(lat=np.nan, lon=8.0), "'lat' has no values", "both")
