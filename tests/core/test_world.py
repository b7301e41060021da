"""The embedded world: network, driver, hazards, recording, camera and the dataset writer
(issues 3 and 11).

Small on purpose: one 3 × 0.5 min dataset (rendered once per module), driver statistics from
simulation only (no rendering), single-frame camera checks.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivefail_core.errors import DrivefailError


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    old = os.environ.get("DRIVEFAIL_CACHE")
    os.environ["DRIVEFAIL_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield os.environ["DRIVEFAIL_CACHE"]
    if old is None:
        os.environ.pop("DRIVEFAIL_CACHE")
    else:
        os.environ["DRIVEFAIL_CACHE"] = old


@pytest.fixture(scope="module")
def net(cache):
    from drivefail_core.world.network import load_network

    return load_network()


@pytest.fixture(scope="module")
def dataset(cache, net, tmp_path_factory):
    from drivefail_core.world.generate import generate_dataset

    out = tmp_path_factory.mktemp("world") / "ds"
    return generate_dataset(out, drives=3, minutes=0.5, seed=11, workers=2, progress=False)


def _signals(folder):
    return {p.parent.name: pd.read_parquet(p) for p in sorted(folder.glob("*/signals.parquet"))}


def _sim(net, seed, minutes=4.0):
    import networkx as nx

    from drivefail_core.world.driver import simulate
    from drivefail_core.world.generate import drive_rng

    g = net.graph()
    nodes = sorted(max(nx.strongly_connected_components(g), key=len))
    return simulate(net, g, nodes, minutes, drive_rng(seed, 0))


@pytest.fixture(scope="module")
def sims(net):
    """Four simulated drives (signals only), 4 min each."""
    return [_sim(net, s) for s in range(4)]


@pytest.fixture(scope="module")
def busy(cache):
    """Nine drives × 5 min as the generator would simulate them (signals only, regions too)."""
    from drivefail_core.world.generate import simulate_dataset

    tables, splits = simulate_dataset(9, 5.0, seed=3)
    return tables, splits


from drivefail_core.testing import COMMA_FIXTURE  # noqa: E402


def _dist_to_segments(p, seg):
    a, b = seg[:, 0], seg[:, 1]
    d = b - a
    t = ((p[:, None] - a[None]) * d[None]).sum(-1) / np.maximum((d * d).sum(-1), 1e-12)[None]
    q = a[None] + np.clip(t, 0, 1)[..., None] * d[None]
    return np.sqrt(((p[:, None] - q) ** 2).sum(-1)).min(axis=1)


# --- network ------------------------------------------------------------------------------------

def test_network_is_helsinki_and_cached(cache, net):
    from drivefail_core.world.network import load_network

    km = sum(np.linalg.norm(np.diff(c, axis=0), axis=1).sum() for c in net.edge_coords) / 1000
    assert 15 < km < 40  # pyrosm's central-Helsinki extract: about 21 km of drivable road
    lat, lon = net.to_wgs84(net.node_xy)
    assert 60.1 < lat.min() and lat.max() < 60.2 and 24.9 < lon.min() and lon.max() < 25.0
    assert net.node_signal.sum() > 20 and (net.node_degree >= 3).sum() > 50
    assert len(net.wall_ab) > 100 and set(net.ground) >= {"road", "sidewalk", "marking"}
    assert (net.edge_width_m >= 2.5).all() and set(np.unique(net.edge_maxspeed_kmh)) <= {30, 40, 50}
    assert list(Path(cache).rglob("network-*.pkl"))  # parsed once, then read from the cache
    again = load_network()
    np.testing.assert_array_equal(again.node_xy, net.node_xy)
    back = again.to_local(lat, lon)
    np.testing.assert_allclose(back, net.node_xy, atol=1e-6)


def test_bad_osm_paths_are_user_errors(cache, tmp_path):
    from drivefail_core.world.network import load_network

    from drivefail_core.errors import BadDataError, NotFoundError

    with pytest.raises(NotFoundError, match="not found"):
        load_network(tmp_path / "missing.osm.pbf")
    junk = tmp_path / "junk.osm.pbf"
    junk.write_bytes(b"this is not a protobuf" * 20)
    with pytest.raises(BadDataError, match="junk.osm.pbf"):
        load_network(junk)


# --- driver -------------------------------------------------------------------------------------

def test_gps_lies_on_the_roads(net, sims):
    seg = net.centreline_segments()
    p = np.concatenate([net.to_local(f.table["lat"], f.table["lon"]) for _, f in sims])
    d = _dist_to_segments(p[::3], seg)
    assert np.median(d) <= 5.0
    assert np.percentile(d, 99) < 15.0


def test_turns_happen_at_intersections(net, sims):
    inter = net.node_xy[net.node_degree >= 3]
    near, big = [], []
    for _, f in sims:
        p = f.pose[:, :2]
        d = np.sqrt(((p[:, None] - inter[None]) ** 2).sum(-1)).min(axis=1)
        near.append(d < 20.0)
        big.append(np.abs(f.table["steer_deg"]) > 150.0)
    near, big = np.concatenate(near), np.concatenate(big)
    assert big.sum() >= 20  # city turns reach hundreds of degrees of wheel angle
    assert near[big].mean() >= 0.85
    assert near[big].mean() > 1.4 * near.mean()  # not just because junctions are everywhere
    # and the scene truth names the turns: steering far left happens where a left turn is next
    turn = np.concatenate([f.table["scene_turn"] for _, f in sims])
    steer = np.concatenate([f.table["steer_deg"] for _, f in sims])
    assert (turn[steer > 150] == "left").mean() > 0.8
    assert (turn[steer < -150] == "right").mean() > 0.8


def test_steering_and_speed_are_plausible(sims):
    steer = np.concatenate([f.table["steer_deg"] for _, f in sims])
    speed = np.concatenate([f.table["speed_kmh"] for _, f in sims])
    curv = np.concatenate([f.table["scene_curvature_1pm"] for _, f in sims])
    limit = np.concatenate([f.table["scene_maxspeed_kmh"] for _, f in sims])
    a = np.abs(steer)
    assert np.percentile(a, 50) < 20 and 150 < np.percentile(a, 99) < 600
    assert speed.min() >= 0 and (speed <= limit * 1.2 + 1).all()
    assert 20 < np.percentile(speed, 95) < 60 and 5 < np.percentile(speed, 50) < 40
    assert 0.02 < (speed < 1).mean() < 0.35  # stops at lights, for pedestrians, in queues
    assert np.corrcoef(steer, curv)[0, 1] > 0.8
    accel = np.diff(speed / 3.6) * 4
    assert np.percentile(np.abs(accel), 99.9) < 7.5


def test_routes_never_run_out(sims):
    """The route is planned longer than the drive: the car never stands at a dead end."""
    for path, f in sims:
        driven_m = f.table["speed_kmh"].sum() / 3.6 / 4
        assert driven_m < path.length_m - 100
        assert (f.table["speed_kmh"][-240:] > 5).any()  # still driving in its last minute


def test_same_seed_same_drive_other_seed_other_drive(net, sims):
    path, f = _sim(net, 0)
    for col, v in f.table.items():
        np.testing.assert_array_equal(v, sims[0][1].table[col], err_msg=col)
    assert not np.array_equal(f.table["lat"], sims[1][1].table["lat"])


def test_scene_truth(sims):
    from drivefail_core.world.driver import HAZARDS, LEAD_NONE_M, OBSTACLE_NONE_M

    t = pd.concat([pd.DataFrame(f.table) for _, f in sims])
    assert (t["scene_dist_to_intersection_m"] >= 0).all()
    assert set(t["scene_turn"]) == {"left", "straight", "right"}
    assert set(t["scene_light"]) <= {"day", "dusk", "night"} and t["scene_light"].nunique() >= 2
    assert set(t["scene_weather"]) <= {"clear", "rain", "fog", "glare"}
    assert set(t["scene_hazard"]) <= {"none", *HAZARDS}
    assert set(t["scene_signal"]) <= {"none", "green", "amber", "red"}
    for c in ("scene_route_choice", "scene_cut_in", "scene_lead_brake", "scene_cross_traffic",
              "scene_pedestrian_on_road"):
        assert t[c].dtype == bool, c
    for c in ("scene_daylight", "scene_rain", "scene_fog", "scene_glare"):
        assert t[c].between(0, 1).all(), c
    ob = t["scene_obstacle_m"]
    assert np.isfinite(ob).all() and (ob >= 0).all() and (ob <= OBSTACLE_NONE_M).all()
    assert np.isfinite(t.select_dtypes("number")).all().all()
    assert t["scene_pedestrian"].dtype == bool and 0.01 < t["scene_pedestrian"].mean() < 0.6
    lead = t["scene_lead_dist_m"]
    assert np.isfinite(lead).all() and (lead > 0).all()
    following = lead < LEAD_NONE_M
    assert 0.05 < following.mean() < 0.8
    # with a car close ahead the driver is slower than when the road is free
    assert t.loc[lead < 15, "speed_kmh"].mean() < t.loc[~following, "speed_kmh"].mean()


def test_conditions_change_smoothly(sims):
    """Rain, fog and light fade in and out over tens of seconds, never from one frame to the next."""
    for _, f in sims:
        for c in ("scene_daylight", "scene_rain", "scene_fog"):
            assert np.abs(np.diff(f.table[c])).max() < 0.03, c


@pytest.mark.skipif(not COMMA_FIXTURE.is_dir(), reason="shared comma2k19 fixture not present")
def test_noise_floor_matches_the_real_comma2k19_segment(busy):
    """On straight stretches the 4 Hz changes of steering and speed have the spread of a real log."""
    from drivefail_core import load_drive
    from drivefail_core.world.recording import straight_changes

    (folder,) = sorted(COMMA_FIXTURE.glob("Example_1/*/40"))
    real_a, real_s = straight_changes(load_drive(folder).signals)
    assert len(real_a) > 200
    tables, _ = busy
    got = [straight_changes(t) for t in tables.values()]
    sim_a, sim_s = np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])
    assert len(sim_a) > 300
    for sim, real in ((sim_a, real_a), (sim_s, real_s)):
        assert 0.5 < sim.std() / real.std() < 2.0, (sim.std(), real.std())
    # quantised like a CAN log: steering in 0.1° steps before resampling, so many changes are 0
    assert (np.abs(sim_a) < 1e-9).mean() > 0.02


def test_drivers_differ(busy):
    """Two humans never take the same street the same way: styles and sensors differ per drive."""
    tables, _ = busy
    speeds = [t.loc[t["speed_kmh"] > 5, "speed_kmh"].median() for t in tables.values()]
    assert np.ptp(speeds) > 2.0


def _stand_in(t):
    """A lagged human as the driving model: Â = low-passed A(t−1), Ŝ = S(t−1)."""
    a, s = t["steer_deg"].to_numpy(), t["speed_kmh"].to_numpy()
    ema = pd.Series(a).ewm(alpha=0.5, adjust=False).mean().to_numpy()
    return a, np.concatenate([a[:1], ema[:-1]]), s, np.concatenate([s[:1], s[:-1]])


def test_hazards_are_played_out_and_labelled(busy):
    from drivefail_core import failure_flags, failure_reduction

    tables, _ = busy
    t = pd.concat(tables.values(), ignore_index=True)
    kinds = set(t["scene_hazard"])
    assert {"cut_in", "lead_brake", "cross_traffic", "pedestrian", "amber", "roadworks", "parked",
            "red_light", "traffic", "none"} <= kinds, kinds
    hz = t["scene_hazard"]
    # the human steers around parked cars and road works, and slows for road works
    assert t.loc[hz.isin(["parked", "roadworks"]), "scene_lane_shift_m"].max() > 1.5
    assert (t.loc[hz == "none", "scene_lane_shift_m"].abs() < 0.05).mean() > 0.9
    assert t.loc[(hz == "roadworks") & (t["scene_obstacle_m"] == 0), "speed_kmh"].median() < 30
    # and brakes harder for what steps, pulls or drives in front than on a free road
    acc = pd.concat([t_["speed_kmh"].diff().fillna(0) / 3.6 * 4 for t_ in tables.values()],
                    ignore_index=True)
    for kind in ("pedestrian", "cut_in", "lead_brake", "cross_traffic"):
        assert acc[hz == kind].quantile(0.02) < acc[hz == "none"].quantile(0.02) - 0.5, kind
    # a lagged-human stand-in for the driving model fails often, and where the scene shows why
    g_all, onset_all, rate_all = [], [], []
    for t_ in tables.values():
        a, a_hat, s, s_hat = _stand_in(t_)
        g = failure_flags(a, a_hat, s, s_hat, 5.0, 2.0)
        before = pd.Series(g).rolling(8, min_periods=1).sum().shift(1).fillna(1).to_numpy()
        onset_all.append(g & (before == 0))
        rate_all.append(np.concatenate([[0, 0], np.abs(a[1:-1] - a[:-2])]))
        g_all.append(g)
    g, onset, rate = map(np.concatenate, (g_all, onset_all, rate_all))
    assert g.mean() >= 0.08
    scene = ~hz.isin(["none", "red_light", "traffic", "weather"]).to_numpy()
    assert g[scene].mean() > g[(hz == "none").to_numpy()].mean()
    assert onset.sum() > 100 and onset[scene].sum() > 0.4 * onset.sum()
    # the steering wheel alone no longer foresees most failures (issue 11: it caught 61-94 %)
    assert failure_reduction(rate, onset, 0.25) < 0.5


def test_route_choice_marks_the_turns_the_camera_cannot_show(busy):
    tables, _ = busy
    t = pd.concat(tables.values(), ignore_index=True)
    rc = t["scene_route_choice"]
    assert 0.01 < rc.mean() < 0.3
    assert (t.loc[rc, "scene_turn"] != "straight").all()
    soon = np.maximum(15, t.loc[rc, "speed_kmh"])  # 3 s at the current speed, or 15 m
    assert (t.loc[rc, "scene_dist_to_intersection_m"] <= soon).all()
    big = t["steer_deg"].abs() > 150
    assert rc[big].mean() > 0.3  # many big turns are route choices (the rest: forced turns)


# --- camera -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def camera(net):
    from drivefail_core.world.camera import Camera

    return Camera(net)


def test_camera_sees_road_conditions_and_objects(camera, sims):
    from drivefail_core.world.camera import CY, H, W

    path, f = sims[0]
    pose = f.pose[40]
    day = camera.render(pose, [], light="day")
    assert day.shape == (H, W, 3) and day.dtype == np.uint8
    bottom = day[-10:, W // 2 - 20:W // 2 + 20].reshape(-1, 3).mean(0)
    assert bottom.max() < 120  # asphalt under the car, not sky or sidewalk
    assert day[: int(CY) - 40].mean() > day[-40:].mean()  # sky above, road below
    night = camera.render(pose, [], light="night")
    assert night.mean() < 0.6 * day.mean()
    rain = camera.render(pose, [], light="day", rain=True, frame_index=3)
    assert rain.std() < day.std()
    glare = camera.render(pose, [], light="day", glare=1.0, sun_rel_rad=0.0)
    assert glare[: int(CY)].mean() > day[: int(CY)].mean() + 10
    # a braking car 12 m ahead fills the middle of the view and lights its brake lamps
    ahead = pose[:2] + 12 * np.array([np.cos(pose[2]), np.sin(pose[2])])
    car = [("car", ahead[0], ahead[1], pose[2], True, 0)]
    with_car = camera.render(pose, car, light="day")
    mid = (slice(int(CY) - 10, int(CY) + 40), slice(W // 2 - 40, W // 2 + 40))
    assert np.abs(with_car[mid].astype(int) - day[mid].astype(int)).mean() > 20
    red = with_car[..., 2].astype(int) - with_car[..., 1].astype(int)
    assert (red > 150).sum() > 4
    ped = [("ped", ahead[0], ahead[1], pose[2], True, 1)]
    assert np.abs(camera.render(pose, ped).astype(int) - day.astype(int)).sum() > 2000


def test_camera_is_deterministic(camera, sims):
    _, f = sims[1]
    i = 100
    args = dict(light=f.light[i], rain=bool(f.rain[i]), glare=float(f.glare[i]),
                sun_rel_rad=float(f.sun_rel_rad[i]), frame_index=i)
    np.testing.assert_array_equal(camera.render(f.pose[i], f.objects[i], **args),
                                  camera.render(f.pose[i], f.objects[i], **args))


# --- dataset writer -----------------------------------------------------------------------------

def test_dataset_layout(dataset):
    import cv2

    splits = json.loads((dataset / "splits.json").read_text())
    assert sorted(splits) == ["1", "2", "3"]
    ids = [d for s in splits.values() for d in s]
    assert len(ids) == len(set(ids)) == 3 and all(len(s) == 1 for s in splits.values())
    assert not list(dataset.parent.glob(".*partial*"))
    for d in ids:
        folder = dataset / d
        meta = json.loads((folder / "drive.json").read_text())
        assert meta["drive_id"] == d and meta["fps"] == 4 and meta["source"] == "drivefail-world"
        assert meta["seed"] == 11 and meta["osm"].endswith(".osm.pbf") and "conditions" in meta
        sig = pd.read_parquet(folder / "signals.parquet")
        assert len(sig) == 120 and np.allclose(np.diff(sig["t"]), 0.25)
        assert (sig["frame"].to_numpy() == np.arange(120)).all()
        cap = cv2.VideoCapture(str(folder / "video.mp4"))
        n = 0
        while cap.grab():
            n += 1
        assert n == 120
        assert int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 480
        assert int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == 270


def test_each_split_drives_its_own_streets(dataset):
    info = json.loads((dataset / "dataset.json").read_text())
    splits = json.loads((dataset / "splits.json").read_text())
    assert info["splits"] == {"1": 1, "2": 1, "3": 1}
    part = info["partition"]
    assert part["split"] is True and part["regions"] == 3 and min(part["region_road_km"]) > 2
    assert sorted(part["region_of_split"].values()) == [0, 1, 2]
    assert info["overlap"]["share"] == 0.0 and info["overlap"]["dataset3_road_km"] > 0
    for k, ids in splits.items():
        for d in ids:
            meta = json.loads((dataset / d / "drive.json").read_text())
            assert meta["split"] == k and meta["region"] == part["region_of_split"][k]
            assert meta["driven_edges"] and "driver" in meta and "sensors" in meta


def test_partition_falls_back_on_a_small_network(net):
    import networkx as nx

    from drivefail_core.world.regions import partition

    g = net.graph()
    nodes = sorted(max(nx.strongly_connected_components(g), key=len))
    centre = net.node_xy[nodes].mean(axis=0)
    small = [n for n in nodes if np.abs(net.node_xy[n] - centre).max() < 220]
    got = partition(net, g, small, seed=0)
    assert got.split is False and "too small" in got.note and len(got.nodes) == 3
    assert all(list(n) == list(small) for n in got.nodes)
    big = partition(net, g, nodes, seed=0)
    assert big.split is True
    assert not set(big.nodes[0]) & set(big.nodes[1]) and not set(big.nodes[1]) & set(big.nodes[2])
    again = partition(net, g, nodes, seed=0)
    assert [list(n) for n in again.nodes] == [list(n) for n in big.nodes]


def test_splits_of_any_size_and_any_extract(cache, tmp_path):
    """--splits sizes the datasets (a larger Dataset 3); another .osm.pbf works the same way."""
    import pyrosm

    from drivefail_core.world.generate import generate_dataset

    out = generate_dataset(tmp_path / "sized", splits=(1, 1, 2), minutes=0.05, seed=4, workers=2,
                           progress=False, osm=pyrosm.get_data("test_pbf"))
    splits = json.loads((out / "splits.json").read_text())
    assert [len(splits[k]) for k in "123"] == [1, 1, 2]
    info = json.loads((out / "dataset.json").read_text())
    assert info["osm"] == "test.osm.pbf" and info["drives"] == 4
    assert info["partition"]["split"] and info["overlap"]["share"] == 0.0
    for bad in ((1, 0, 2), (1, 1), ("a", 1, 1), (1.5, 1, 1)):
        with pytest.raises(DrivefailError, match="--splits"):
            generate_dataset(tmp_path / "bad", splits=bad, minutes=0.05)
    with pytest.raises(DrivefailError, match="add up to 4"):
        generate_dataset(tmp_path / "bad", drives=6, splits=(1, 1, 2), minutes=0.05)


def test_every_generated_drive_loads(dataset):
    from drivefail_core.sources import load_dataset, load_drive

    for folder in sorted(p for p in dataset.iterdir() if p.is_dir()):
        drive = load_drive(folder)
        raw = pd.read_parquet(folder / "signals.parquet")
        assert drive.drive_id == folder.name and len(drive) == len(raw)
        assert drive.has_gps and drive.has_frames
        np.testing.assert_allclose(drive.signals["steer_deg"], raw["steer_deg"], atol=1e-9)
        assert {"scene_turn", "scene_lead_dist_m", "scene_light"} <= set(drive.signals.columns)
        frames = drive.read_frames([0, 60, 119])
        assert frames.shape == (3, 270, 480, 3)
    drives, splits = load_dataset(dataset)
    assert len(drives) == 3 and sorted(splits) == ["1", "2", "3"]


def test_generate_is_deterministic_whatever_the_workers(dataset, tmp_path):
    from drivefail_core.world.generate import generate_dataset

    again = generate_dataset(tmp_path / "again", drives=3, minutes=0.5, seed=11, workers=1,
                             progress=False)
    a, b = _signals(dataset), _signals(again)
    assert a.keys() == b.keys()
    for k in a:
        pd.testing.assert_frame_equal(a[k], b[k])
    assert json.loads((dataset / "splits.json").read_text()) == \
        json.loads((again / "splits.json").read_text())
    stable = lambda p: {k: v for k, v in json.loads(p.read_text()).items()  # noqa: E731
                        if k not in ("generate_s", "workers")}
    assert stable(dataset / "dataset.json") == stable(again / "dataset.json")
    for d in a:
        assert (dataset / d / "drive.json").read_text() == (again / d / "drive.json").read_text()


def test_generate_rejects_bad_arguments(cache, dataset, tmp_path):
    from drivefail_core.world.generate import generate_dataset

    with pytest.raises(DrivefailError, match="multiple of 3"):
        generate_dataset(tmp_path / "a", drives=4, minutes=1)
    with pytest.raises(DrivefailError, match="--minutes"):
        generate_dataset(tmp_path / "b", drives=3, minutes=0)
    with pytest.raises(DrivefailError, match="--seed"):
        generate_dataset(tmp_path / "d", drives=3, minutes=0.1, seed=-1)
    (tmp_path / "file").write_text("x")
    with pytest.raises(DrivefailError, match="not a folder"):
        generate_dataset(tmp_path / "file", drives=3, minutes=0.1)
    with pytest.raises(DrivefailError, match="not empty"):
        generate_dataset(dataset, drives=3, minutes=0.1)
    with pytest.raises(DrivefailError, match="not found"):
        generate_dataset(tmp_path / "c", drives=3, minutes=0.1, osm=tmp_path / "nope.osm.pbf")


def test_cli_generate_then_validate(cache, tmp_path, capsys):
    from drivefail_core.cli import main

    out = tmp_path / "cli"
    assert main(["generate", str(out), "--drives", "3", "--minutes", "0.1", "--seed", "2",
                 "--workers", "1"]) == 0
    for d in sorted(p for p in out.iterdir() if p.is_dir()):
        assert main(["validate", str(d)]) == 0
    assert "helsinki-s2-000" in capsys.readouterr().out
    assert main(["generate", str(out), "--drives", "5"]) == 1
    assert "multiple of 3" in capsys.readouterr().err
    sized = tmp_path / "sized"
    assert main(["generate", str(sized), "--splits", "1,1,2", "--minutes", "0.05", "--workers",
                 "1"]) == 0
    assert "1 / 1 / 2 drives" in capsys.readouterr().out
    assert main(["generate", str(tmp_path / "x"), "--splits", "1,x,2"]) == 1
    assert "--splits" in capsys.readouterr().err


def test_generate_from_a_script_without_main_guard(cache, tmp_path):
    """Workers are fresh interpreters: a user's plain script (no __main__ guard) must work."""
    import subprocess
    import sys

    script = tmp_path / "plain.py"
    out = tmp_path / "plain"
    script.write_text("from drivefail_core.world import generate_dataset\n"
                      f"generate_dataset({str(out)!r}, drives=3, minutes=0.05, workers=2, "
                      "progress=False)\nprint('done')\n")
    got = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, env=dict(os.environ))
    assert got.returncode == 0, got.stderr[-2000:]
    assert got.stdout.strip().endswith("done")
    assert len(list(out.glob("*/video.mp4"))) == 3
