"""Synthetic runs for tests and benchmarks: plausible frames tables without training anything.

:func:`synthetic_frames` simulates drives on curvy roads near Helsinki (4 Hz): a human driver's
steering and speed, a driving model whose errors concentrate in "hard" stretches (sharp curves,
intersections, dense traffic), hazard heads that rise in the seconds before the model fails, and
a weakly informative MC-dropout score. :func:`write_synthetic_run` stores one through
:func:`drivefail_core.runs.write_run`, so it is a valid run in every respect (optionally with a
small real video per drive). Nothing here is a result: it is test material.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from .constants import (ENSEMBLE_COLUMN, FPS, GRID_T_A_DEG, GRID_T_S_KMH, HORIZON, NOW_PREFIX,
                        PAPER_THRESHOLDS, SIGNALS_PREFIX, Threshold)
from .errors import DrivefailError
from .metrics import failure_flags
from .runs import open_run, write_run

HELSINKI = (60.1699, 24.9384)
WHEELBASE_M, STEER_RATIO = 2.7, 15.0
WEATHER = ("clear", "overcast", "rain", "snow")


def synthetic_heads(grid: bool = True) -> list[dict]:
    """``run.json`` hazard heads: the paper's three, plus a T_a × T_s grid when ``grid``."""
    heads = [{"column": th.column, "t_a": th.t_a_deg, "t_s": th.t_s_kmh, "kind": "paper"}
             for th in PAPER_THRESHOLDS]
    if grid:
        heads += [{"column": Threshold(a, s).column, "t_a": a, "t_s": s, "kind": "grid"}
                  for a in GRID_T_A_DEG for s in GRID_T_S_KMH if (a, s) not in PAPER_THRESHOLDS]
    return heads


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Moving average (same length) — cheap low-pass noise."""
    if width <= 1:
        return x
    c = np.cumsum(np.concatenate(([0.0], x)))
    half = width // 2
    lo = np.clip(np.arange(len(x)) - half, 0, len(x))
    hi = np.clip(np.arange(len(x)) + half + 1, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo)


def _frames_to_next(g: np.ndarray, segment_end: np.ndarray) -> np.ndarray:
    """Frames until the next failure in the same segment (inf when none is left)."""
    n = len(g)
    idx = np.arange(n)
    nxt = np.minimum.accumulate(np.where(g, idx, n)[::-1])[::-1]
    return np.where(nxt <= segment_end, nxt - idx, np.inf)


def _drive(rng: np.random.Generator, n: int, index: int) -> dict:
    """One drive's human signals, GPS track and difficulty, vectorised over its frames."""
    dt = 1.0 / FPS
    # Curvature (1/m): gentle bends plus sharp turns at "intersections".
    kappa = _smooth(rng.normal(0, 0.004, n), 41) * 6
    n_turns = max(1, n // 240)
    turns = rng.integers(0, n, n_turns)
    turn_sign = rng.choice([-1.0, 1.0], n_turns)
    bump = np.zeros(n)
    np.add.at(bump, turns, turn_sign)
    kappa += _smooth(bump, 17) * 17 * rng.uniform(0.02, 0.05)
    intersection = np.clip(_smooth(np.abs(bump), 25) * 25, 0, 1)
    traffic = np.clip(_smooth(rng.normal(0, 1, n), 161) * 6 + 0.3, 0, 1)
    speed_kmh = np.clip(55 - 900 * np.abs(kappa) - 25 * traffic
                        + _smooth(rng.normal(0, 3, n), 21) * 4, 3, 100)
    v_ms = speed_kmh / 3.6
    heading = rng.uniform(0, 2 * np.pi) + np.cumsum(kappa * v_ms * dt)
    x_m = np.cumsum(v_ms * np.cos(heading) * dt)
    y_m = np.cumsum(v_ms * np.sin(heading) * dt)
    lat0 = HELSINKI[0] + rng.uniform(-0.03, 0.03)
    lon0 = HELSINKI[1] + rng.uniform(-0.06, 0.06)
    lat = lat0 + y_m / 111_320.0
    lon = lon0 + x_m / (111_320.0 * np.cos(np.radians(lat0)))
    steer_deg = np.degrees(np.arctan(WHEELBASE_M * kappa)) * STEER_RATIO
    steer_deg += _smooth(rng.normal(0, 0.8, n), 5)
    difficulty = np.clip(0.55 * np.abs(kappa) / 0.02 + 0.6 * intersection + 0.35 * traffic, 0, 1)
    return {"steer_deg": steer_deg, "speed_kmh": speed_kmh, "lat": lat, "lon": lon,
            "difficulty": difficulty, "traffic": traffic, "curvature": kappa,
            "weather": WEATHER[index % len(WEATHER)]}


def synthetic_frames(n_frames: int, n_drives: int | None = None, seed: int = 0, *,
                     grid: bool = True, scenes: bool = True, video: bool = False,
                     predictors: bool = False) -> pd.DataFrame:
    """A plausible ``frames.parquet`` table of ``n_frames`` rows over ``n_drives`` drives.

    Columns: docs/design.md's run-store columns, a hazard column per :func:`synthetic_heads`
    (rising before that threshold's failures), ``mc_score``, ``scene_weather``,
    ``scene_traffic`` and ``scene_curvature_1pm`` when ``scenes``, and ``video`` /
    ``video_frame`` (``media/<drive_id>.mp4``) when ``video``. With ``predictors``, the other
    score columns a demo run has (:func:`predictor_heads`): per paper head the signals-only
    ablation ``signals_<c>`` and the "now" heads ``now_<c>``, ``signals_now_<c>``, and
    ``mc_sigma_steer_deg``, ``mc_sigma_speed_kmh``, ``ensemble_score``. Same seed, same table.
    """
    n_frames = int(n_frames)
    if n_drives is None:
        n_drives = int(np.clip(n_frames // 2400, 1, 200))
    if n_frames < 2 * n_drives or n_drives < 1:
        raise DrivefailError(f"synthetic_frames: need at least 2 frames per drive, got "
                             f"{n_frames} frames for {n_drives} drives")
    rng = np.random.default_rng(seed)
    sizes = np.full(n_drives, n_frames // n_drives)
    sizes[: n_frames % n_drives] += 1
    drives = [_drive(rng, int(n), i) for i, n in enumerate(sizes)]
    cat = lambda k: np.concatenate([d[k] for d in drives])  # noqa: E731
    drive_ids = np.repeat([f"sim-{i + 1:04d}" for i in range(n_drives)], sizes)
    frame = np.concatenate([np.arange(n) for n in sizes])
    steer, speed, difficulty = cat("steer_deg"), cat("speed_kmh"), cat("difficulty")

    # The model: close to the human on easy road, wrong in hard stretches (errors ~ difficulty²).
    hard = difficulty ** 2
    steer_pred = steer + _smooth(rng.normal(0, 1, n_frames), 3) * (3.4 + 14 * hard)
    speed_pred = np.maximum(speed + _smooth(rng.normal(0, 1, n_frames), 3) * (1.0 + 6 * hard), 0)

    ends = np.cumsum(sizes) - 1
    segment_end = np.repeat(ends, sizes)
    df = pd.DataFrame({
        "drive_id": drive_ids, "frame": frame, "t": frame / FPS,
        "lat": cat("lat"), "lon": cat("lon"),
        "steer_deg": steer, "steer_pred_deg": steer_pred,
        "speed_kmh": speed, "speed_pred_kmh": speed_pred,
    })
    # MC dropout: the model's spread grows a little where it struggles — weakly informative.
    df["mc_score"] = (0.4 * difficulty + np.abs(rng.normal(0, 0.5, n_frames))).astype(np.float32)
    noise = _smooth(rng.normal(0, 1, n_frames), 9) * 3.0
    for head in synthetic_heads(grid):
        g = failure_flags(steer, steer_pred, speed, speed_pred, head["t_a"], head["t_s"])
        ahead = _frames_to_next(g, segment_end)  # the head sees 2 s ahead: rises before failures
        logit = -2.0 + 1.2 * np.exp(-ahead / 6.0) + 0.8 * difficulty + noise
        df[head["column"]] = (1.0 / (1.0 + np.exp(-logit))).astype(np.float32)
    if predictors:
        _predictor_columns(df, np.random.default_rng(seed + 7919), difficulty, segment_end)
    if scenes:
        df["scene_weather"] = np.repeat([d["weather"] for d in drives], sizes)
        df["scene_traffic"] = cat("traffic").astype(np.float32)
        df["scene_curvature_1pm"] = cat("curvature").astype(np.float32)
    if video:
        df["video"] = np.char.add(np.char.add("media/", drive_ids.astype(str)), ".mp4")
        df["video_frame"] = frame
    return df


def predictor_heads() -> dict:
    """run.json's ``baseline_heads`` and ``now_heads`` of :func:`synthetic_frames`'s
    ``predictors`` columns (as ``evaluation.evaluate`` writes them)."""
    paper = synthetic_heads(grid=False)
    return {"baseline_heads": [{**h, "column": SIGNALS_PREFIX + h["column"], "kind": "signals_only"}
                               for h in paper],
            "now_heads": [{**h, "column": prefix + NOW_PREFIX + h["column"], "kind": kind, "horizon": 0}
                          for prefix, kind in (("", "now"), (SIGNALS_PREFIX, "signals_only_now"))
                          for h in paper]}


def _predictor_columns(df: pd.DataFrame, rng: np.random.Generator, difficulty: np.ndarray,
                       segment_end: np.ndarray) -> None:
    n = len(df)
    err = np.abs(df["steer_deg"] - df["steer_pred_deg"]).to_numpy()
    for head in synthetic_heads(grid=False):
        g = failure_flags(df["steer_deg"], df["steer_pred_deg"], df["speed_kmh"],
                          df["speed_pred_kmh"], head["t_a"], head["t_s"])
        ahead = _frames_to_next(g, segment_end)
        c = head["column"]
        for col, sharp, weight in ((SIGNALS_PREFIX + c, 6.0, 0.6), (NOW_PREFIX + c, 1.5, 1.4),
                                   (SIGNALS_PREFIX + NOW_PREFIX + c, 1.5, 0.7)):
            logit = -2.0 + weight * np.exp(-ahead / sharp) + 0.5 * difficulty + rng.normal(0, 0.8, n)
            df[col] = (1.0 / (1.0 + np.exp(-logit))).astype(np.float32)
    df["mc_sigma_steer_deg"] = (0.5 + 0.05 * err + np.abs(rng.normal(0, 0.6, n))).astype(np.float32)
    df["mc_sigma_speed_kmh"] = (0.2 + 0.3 * difficulty + np.abs(rng.normal(0, 0.2, n))).astype(np.float32)
    df[ENSEMBLE_COLUMN] = (0.3 * difficulty + np.abs(rng.normal(0, 0.4, n))).astype(np.float32)


def frame_marker(video_frame: int) -> int:
    """The grey level of the marker square in frame ``video_frame`` of a synthetic video."""
    return 40 + (int(video_frame) * 37) % 176


def write_synthetic_video(path, steer_deg, speed_kmh, size: tuple[int, int] = (128, 96)) -> Path:
    """A small mp4v video, one frame per row: a road bending with the steering, and a marker
    square (top-left, grey level :func:`frame_marker`) that tells which frame it is."""
    import cv2

    w, h = size
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(FPS), (w, h))
    if not out.isOpened():
        raise DrivefailError(f"{path}: OpenCV cannot write an mp4v video here")
    try:
        horizon = h // 2
        for i, (a, v) in enumerate(zip(steer_deg, speed_kmh)):
            img = np.empty((h, w, 3), np.uint8)
            img[:horizon] = (200, 170, 120)  # sky (BGR)
            img[horizon:] = (70, 110, 70)  # grass
            vx = int(w / 2 - np.clip(a, -180, 180) / 180 * w / 2)  # vanishing point follows steering
            road = np.array([[w * 0.1, h], [w * 0.9, h], [vx + 3, horizon], [vx - 3, horizon]], np.int32)
            cv2.fillConvexPoly(img, road, (90, 90, 90))
            cv2.line(img, (w // 2, h), (vx, horizon), (230, 230, 230), 1)
            bar = int(np.clip(v / 100, 0, 1) * (w - 8))
            cv2.rectangle(img, (4, h - 6), (4 + bar, h - 3), (0, 200, 255), -1)
            m = frame_marker(i)
            img[2:18, 2:18] = (m, m, m)
            out.write(img)
    finally:
        out.release()
    return path


def write_synthetic_run(data_root, run_id: str = "synthetic", n_frames: int = 2000,
                        n_drives: int | None = None, seed: int = 0, *, with_video: bool = False,
                        grid: bool = True, scenes: bool = True, video_size=(128, 96),
                        drive_names: list[str] | None = None, meta: dict | None = None,
                        predictors: bool = False):
    """Write a synthetic run through :func:`write_run` and return it opened (a ``Run``).

    ``with_video``: one small real mp4v video per drive in ``media/`` (frame explorer tests).
    ``drive_names``: drive ids to use instead of ``sim-0001`` … (any text: the hostile-input
    tests use markup; the media files keep their plain names). ``meta``: run.json entries to add.
    ``predictors``: the demo's other score columns and their run.json heads (:func:`predictor_heads`).
    """
    frames = synthetic_frames(n_frames, n_drives, seed, grid=grid, scenes=scenes, video=with_video,
                              predictors=predictors)
    if drive_names is not None:
        plain = list(pd.unique(frames["drive_id"]))
        if len(drive_names) != len(plain):
            raise DrivefailError(f"drive_names: expected {len(plain)} names, got {len(drive_names)}")
        frames["drive_id"] = frames["drive_id"].map(dict(zip(plain, drive_names)))
    ids = list(pd.unique(frames["drive_id"]))
    meta = {
        "source": "synthetic", "splits": {"1": [], "2": [], "3": ids},
        "config": {"generator": "drivefail_core.testing.synthetic_frames", "seed": seed,
                   "n_frames": int(n_frames)},
        "fps": FPS, "horizon": HORIZON, "mc_passes": 20, "hazard_heads": synthetic_heads(grid),
        **(predictor_heads() if predictors else {}), **(meta or {}),
    }
    with tempfile.TemporaryDirectory(prefix="drivefail-synth-") as tmp:
        media = {}
        if with_video:
            for rel, rows in frames.groupby("video", sort=False):
                media[rel] = write_synthetic_video(Path(tmp) / rel, rows["steer_deg"].to_numpy(),
                                                   rows["speed_kmh"].to_numpy(), video_size)
        path = write_run(data_root, run_id, frames, meta, media=media)
    return open_run(path)


# --- source fixtures: each format's exact layout, for loader and CLI tests ---------------------
# Frames spell their own index in 8 binary bands, so a test can tell which frame a reader gave.

COMMA_FIXTURE = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "comma2k19"
W, H = 64, 48
BITS = 8


def save_array(path: Path, a):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:  # np.save(path) would add ".npy"; the dataset has no extension
        np.save(f, np.asarray(a))


def coded_frame(i: int) -> np.ndarray:
    """BGR image whose 8 vertical bands spell ``i`` in binary (white = 1)."""
    img = np.zeros((H, W, 3), np.uint8)
    for b in range(BITS):
        if (i >> b) & 1:
            img[:, b * 8:(b + 1) * 8] = 255
    return img


def decode(frames: np.ndarray) -> list[int]:
    """Frame indices from RGB frames of any size (bands are 1/8 of the width)."""
    w = frames.shape[2]
    xs = ((np.arange(BITS) + 0.5) * w / BITS).astype(int)
    bits = frames[:, frames.shape[1] // 2, xs, 0] > 128
    return (bits * (1 << np.arange(BITS))).sum(axis=1).tolist()


def write_mp4(path: Path, n: int, fps: float = 10.0) -> Path:
    import cv2

    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (W, H))
    if not vw.isOpened():
        raise DrivefailError(f"{path}: OpenCV cannot write an mp4v video here")
    for i in range(n):
        vw.write(coded_frame(i))
    vw.release()
    return path


def write_image(path: Path, i: int) -> str:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), coded_frame(i)):
        raise DrivefailError(f"{path}: OpenCV cannot write this image")
    return str(path)


def signals(n=100, rate=10.0, gps=True):
    t = np.arange(n) / rate
    df = pd.DataFrame({"t": t, "steer_deg": 20 * np.sin(t / 2), "speed_kmh": 40 + t})
    if gps:
        df["lat"] = 47.37 + 1e-5 * t
        df["lon"] = 8.54 + 1e-5 * t
    return df


def native_folder(tmp_path, name="drv", fmt="csv", gps=True, n=100, **meta) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    df = signals(n=n, gps=gps)
    if fmt == "csv":
        df.to_csv(folder / "signals.csv", index=False)
    else:
        df.to_parquet(folder / "signals.parquet", index=False)
    if meta:
        (folder / "drive.json").write_text(json.dumps(meta))
    return folder


def drive360_csv(tmp_path, chapters=(3, 7), n=40, images=True, name="drive360_train.csv"):
    rows = []
    for c in chapters:
        for i in range(n):
            rows.append({
                "cameraFront": f"Sample1/{c}/cameraFront/img{i:05d}.jpg",
                "cameraRear": f"Sample1/{c}/cameraRear/img{i:05d}.jpg",
                "canSpeed": 10.0 + i / 10 + c,
                "canSteering": -5.0 + i / 4,
                "hereMmLatitude": 47.4 + i * 1e-5,
                "hereMmLongitude": 8.5 + i * 1e-5,
                "chapter": c,
                "hereSpeedLimit": 50,
            })
            if images:
                write_image(tmp_path / rows[-1]["cameraFront"], c * 10 + i % 10)
    path = tmp_path / name
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def comma_segment(tmp_path, route="deadbeef12345678|2018-07-01--10-00-00", seg="4", n=600,
                  gnss=True):
    folder = tmp_path / route / seg
    t0 = 5000.0
    t_can = t0 + np.arange(n) / 100.0
    save_array(folder / "processed_log/CAN/speed/t", t_can)
    save_array(folder / "processed_log/CAN/speed/value", (10 + t_can - t0)[:, None])
    save_array(folder / "processed_log/CAN/steering_angle/t", t_can + 0.003)
    save_array(folder / "processed_log/CAN/steering_angle/value", np.full(n, -3.5))
    if gnss:
        t_g = t0 + 0.05 + np.arange(n // 10) / 10.0
        v = np.zeros((len(t_g), 6))
        v[:, 0], v[:, 1] = 37.7 + (t_g - t0) * 1e-4, -122.4
        save_array(folder / "processed_log/GNSS/live_gnss_ublox/t", t_g)
        save_array(folder / "processed_log/GNSS/live_gnss_ublox/value", v)
    save_array(folder / "global_pose/frame_times", t0 + 0.005 + np.arange(n // 5) / 20.0)
    return folder


def udacity_challenge(tmp_path, zeros=3, n=30, images=True):
    folder = tmp_path / "HMB_1"
    folder.mkdir()
    rows = []
    ts0 = 1479424215880976321
    k = 0
    for i in range(zeros + n):
        for cam in ("left", "center", "right"):
            ts = ts0 + i * 50_000_000 + {"left": 1, "center": 2, "right": 3}[cam] * 1000
            live = i >= zeros
            fname = f"{cam}/{ts}.jpg"
            rows.append(dict(index=k, timestamp=ts, width=W, height=H, frame_id=f"{cam}_camera",
                             filename=fname, angle=0.1 * (i - zeros) if live else 0.0,
                             torque=0.5 if live else 0.0, speed=(10.0 + i) if live else 0.0,
                             lat=37.4 if live else 0.0, long=-122.1 if live else 0.0,
                             alt=-30.0 if live else 0.0))
            k += 1
            if images and cam == "center":
                write_image(folder / fname, i)
    pd.DataFrame(rows).to_csv(folder / "interpolated.csv", index=False)
    return folder


def udacity_sim(tmp_path, n=40, header=False, windows=True):
    folder = tmp_path / "track1"
    (folder / "IMG").mkdir(parents=True)
    lines = []
    for i in range(n):
        ms = 100 * i
        stamp = f"2016_12_01_13_{30 + ms // 60000:02d}_{(ms // 1000) % 60:02d}_{ms % 1000:03d}"
        names = [f"{cam}_{stamp}.jpg" for cam in ("center", "left", "right")]
        write_image(folder / "IMG" / names[0], i)
        root = "C:\\Users\\me\\Desktop\\IMG\\" if windows else "/home/me/sim/IMG/"
        lines.append(", ".join(root + nm for nm in names)
                     + f", {0.02 * i - 0.4:.4f}, 0.5, 0, {10 + i * 0.1:.4f}")
    text = ("center,left,right,steering,throttle,brake,speed\n" if header else "") + "\n".join(lines)
    (folder / "driving_log.csv").write_text(text + "\n")
    return folder


# --- a tiny trainable dataset ---------------------------------------------------------------

# a training preset that runs in seconds, and a dataset it can learn something from
TINY = dict(resize=20, crop=16, batch_size=8, run_length=4, epochs=2, failure_epochs=1,
            checkpoint_steps=3, lr=1e-3, threads=1)


def make_tiny_dataset(root: Path, n_drives: int = 3, n: int = 48, seed: int = 0) -> Path:
    """Native drives whose 48×27 video shows a bar where the steering points, so there is
    something to learn; splits 1/2/3 one drive each (more drives go round robin)."""
    import cv2

    from .sources.native import write_native_drive

    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    ids = []
    for i in range(n_drives):
        did = f"tiny{i}"
        t = np.arange(n) * 0.25
        steer = 30 * np.sin(t / 2 + i) + rng.normal(0, 2, n)
        speed = 30 + 10 * np.cos(t / 3 + i)
        tmp = root / f"_{did}.mp4"
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), 4.0, (48, 27))
        for a, s in zip(steer, speed):
            img = np.full((27, 48, 3), 40, np.uint8)
            x = int(np.clip(24 + a / 3, 12, 36))
            img[:, x - 2:x + 2] = (255, int(s * 4) % 255, 80)
            vw.write(img)
        vw.release()
        df = pd.DataFrame({"t": t, "steer_deg": steer, "speed_kmh": speed,
                           "lat": 60.17 + t * 1e-5, "lon": 24.94 + t * 1e-5,
                           "frame": np.arange(n), "scene_road": ["urban"] * n})
        write_native_drive(root / did, df, {"drive_id": did, "fps": 4.0, "source": "native"},
                           video_src=tmp, move_video=True)
        ids.append(did)
    splits = {str(k + 1): ids[k::3] for k in range(3)}
    (root / "splits.json").write_text(json.dumps(splits))
    return root


def tiny_preset():
    """The ``cpu`` preset shrunk to seconds of training (tests only)."""
    from .training import get_preset

    return get_preset("cpu", **TINY)


# --- an external driving model for the "bring your own model" example ---------------------------

def lagged_predictions(drive, lag_s: float = 0.25, smooth_s: float = 0.5,
                       rate_hz: float = 10.0) -> pd.DataFrame:
    """A stand-in for another team's driving model: the human's steering and speed, late by
    ``lag_s`` and low-passed over ``smooth_s`` (a moving average), logged at ``rate_hz`` on the
    drive's clock (``t`` from 0), as a prediction table (docs/formats.md)."""
    sig = drive.signals
    t4 = sig["t"].to_numpy(np.float64)
    t = np.arange(0.0, t4[-1] + 1e-9, 1.0 / rate_hz)
    width = max(1, int(round(smooth_s * FPS)))
    out = {"t": t}
    for src, col in (("steer_deg", "steer_pred_deg"), ("speed_kmh", "speed_pred_kmh")):
        x = pd.Series(sig[src].to_numpy(np.float64)).rolling(width, min_periods=1).mean()
        out[col] = np.interp(t - lag_s, t4, x.to_numpy())  # the start holds the first value
    return pd.DataFrame(out)


def write_lagged_predictions(dataset, out, **kw) -> Path:
    """:func:`lagged_predictions` for every recording of ``dataset`` into ``out``, one CSV each
    (a block's recording once)."""
    from .atomic import write_text
    from .sources import load_dataset

    drives, _ = load_dataset(dataset)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for d in drives.values():
        if "block_of" not in d.meta:
            write_text(out / f"{d.drive_id}.csv", lagged_predictions(d, **kw).to_csv(index=False))
    return out


COMMA_SEGMENT = COMMA_FIXTURE / "Example_1" / "b0c9d2329ad1606b_2018-08-02--08-34-47" / "40"


def comma_dataset(root, segment=COMMA_SEGMENT) -> Path | None:
    """A dataset folder at ``root`` holding the real comma2k19 ``segment`` of the shared
    fixtures (linked, no splits.json yet); None when the segment is not there."""
    segment = Path(segment)
    if not segment.is_dir():
        return None
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    (root / "seg40").symlink_to(segment.resolve())
    return root


def imported_example(root, comma: bool = True) -> dict[str, Path]:
    """The "bring your own driving model" example at test size, under ``root``: the lagged
    model's predictions on tiny world drives (with video: a camera-based failure predictor),
    evaluated as run ``byom-world``; and with ``comma``, where the shared fixtures hold the
    comma2k19 segment, the same on that real recording cut ``--by time`` into blocks
    (no video: signals-only), run ``byom-comma``. Returns the run folders by name."""
    from .imported import evaluate_imported
    from .sources import load_dataset
    from .splitting import split_dataset

    root = Path(root)
    world = make_tiny_dataset(root / "world")
    datasets = {"byom-world": world}
    folder = comma_dataset(root / "comma") if comma else None
    if folder is not None:
        split_dataset(folder, "time", seed=0, block_s=20)
        datasets["byom-comma"] = folder
    out = {}
    for run_id, ds in datasets.items():
        preds = write_lagged_predictions(ds, root / f"{run_id}-predictions")
        drives, splits = load_dataset(ds)
        out[run_id] = evaluate_imported(drives, splits, preds, root / "data", run_id=run_id,
                                        source=str(ds), preset=tiny_preset())
    return out
