"""Write a dataset of simulated drives: native drive folders + ``splits.json``.

Each drive is simulated (``driver``), rendered (``camera``) and encoded as ``video.mp4`` (mp4v,
480×270, 4 fps: frame i is signals row i) in one worker process; drives run in parallel on the
available cores. A drive folder appears only when complete (temp folder + rename), and the
dataset folder only when every drive is in it.

Workers are fresh interpreters (``python -m drivefail_core.world.generate --worker``), not
multiprocessing children: forking a parent that has run OpenCV or torch thread pools deadlocks,
and multiprocessing's spawn re-runs the caller's ``__main__`` (breaking scripts without a main
guard). Each worker reports rendered frames on stdout for the progress bar.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .. import atomic, errors
from ..errors import BadDataError, DrivefailError
from .driver import FPS, LEAD_NONE_M, OBSTACLE_NONE_M, STEER_RATIO, WHEELBASE_M, simulate
from .regions import Partition, partition

SOURCE = "drivefail-world"
GENERATOR_VERSION = 2
ATTRIBUTION = "Map data © OpenStreetMap contributors, ODbL (openstreetmap.org/copyright)"

_W: dict = {}  # per-process world: network, graph, region graphs, camera, progress callback
_PROGRESS = "drivefail-progress "


def _init_worker(osm, regions=None, counter=None) -> None:
    import cv2

    from .camera import Camera
    from .network import load_network

    cv2.setNumThreads(1)  # one drive per core; OpenCV's own threads would only contend
    net = load_network(osm)
    _W.update(net=net, graph=net.graph(), regions=regions, region_graphs={}, camera=Camera(net),
              counter=counter)


def _tick(n: int) -> None:
    c = _W.get("counter")
    if c is not None:
        c(n)


def drive_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(index), 0xD21FE])


def _region(r: int):
    """The routing graph and nodes of region ``r`` (built once per process)."""
    if r not in _W["region_graphs"]:
        nodes = sorted(_W["regions"][r])
        _W["region_graphs"][r] = (_W["graph"].subgraph(nodes).copy(), nodes)
    return _W["region_graphs"][r]


def _simulate(seed: int, index: int, minutes: float, region: int):
    graph, nodes = _region(region)
    return simulate(_W["net"], graph, nodes, minutes, drive_rng(seed, index))


def _write_drive(task: tuple) -> dict:
    import cv2
    import pandas as pd

    folder, drive_id, seed, index, minutes, split, region = task
    net, camera = _W["net"], _W["camera"]
    path, fr = _simulate(seed, index, minutes, region)
    # the drive folder appears whole or not at all
    with atomic.staged_dir(Path(folder)) as tmp:
        from .camera import H, W

        video = tmp / "video.mp4"
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
        if not writer.isOpened():
            raise DrivefailError(f"{video}: OpenCV cannot write mp4v video here")
        n = len(fr.pose)
        done = 0
        for i in range(n):
            writer.write(camera.render(fr.pose[i], fr.objects[i], light=float(fr.light[i]),
                                       rain=float(fr.rain[i]), fog=float(fr.fog[i]),
                                       glare=float(fr.glare[i]),
                                       sun_rel_rad=float(fr.sun_rel_rad[i]), frame_index=i))
            if i - done >= 47:
                _tick(i - done)
                done = i
        writer.release()
        _tick(n - done)

        table = pd.DataFrame(fr.table)
        table.to_parquet(tmp / "signals.parquet", index=False)
        light = table["scene_light"].value_counts(normalize=True).round(4).to_dict()
        weather = table["scene_weather"].value_counts(normalize=True).round(4).to_dict()
        hazard = table["scene_hazard"].value_counts(normalize=True).round(4).to_dict()
        meta = {
            "drive_id": drive_id,
            "fps": FPS,
            "source": SOURCE,
            "seed": int(seed),
            "drive_index": int(index),
            "split": str(split),
            "region": int(region),
            "osm": Path(net.osm).name,
            "attribution": ATTRIBUTION,
            "frames": int(n),
            "duration_s": float(n / FPS),
            "route_km": round(float(path.length_m) / 1000, 3),
            "driven_km": round(float(table["speed_kmh"].sum() / 3.6 / FPS) / 1000, 3),
            "conditions": {"light": light, "weather": weather},
            "hazards": hazard,
            "driver": {k: round(float(v), 3) for k, v in asdict(fr.style).items()},
            "sensors": {k: round(float(v), 4) for k, v in asdict(fr.sensors).items()},
            "camera": {"width": W, "height": H, "focal_px": 330.0, "height_m": 1.4},
            "vehicle": {"wheelbase_m": WHEELBASE_M, "steer_ratio": STEER_RATIO},
            "scene_lead_dist_m_none": LEAD_NONE_M,
            "scene_obstacle_m_none": OBSTACLE_NONE_M,
            "driven_edges": [int(e) for e in fr.driven_edges],  # network edge rows (overlap)
            "generator_version": GENERATOR_VERSION,
        }
        (tmp / "drive.json").write_text(json.dumps(meta, indent=2))
    return meta


def _run_workers(osm: str, regions: list, tasks: list, workers: int, bar) -> None:
    """Run the drives in ``workers`` fresh interpreters (round robin), feeding the progress bar."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # works from a source checkout too
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("OMP_NUM_THREADS", "1")
    procs, errs, readers = [], [], []
    lock = threading.Lock()

    def read(proc):
        for line in proc.stdout:
            if line.startswith(_PROGRESS):
                with lock:
                    bar.update(int(line[len(_PROGRESS):]))

    try:
        for j in range(workers):
            job = json.dumps({"osm": str(osm), "regions": regions, "tasks": tasks[j::workers]})
            err = tempfile.TemporaryFile(mode="w+")
            proc = subprocess.Popen([sys.executable, "-m", "drivefail_core.world.generate",
                                     "--worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    stderr=err, text=True, env=env)
            proc.stdin.write(job)
            proc.stdin.close()
            procs.append(proc)
            errs.append(err)
            readers.append(threading.Thread(target=read, args=(proc,), daemon=True))
            readers[-1].start()
        for proc, reader, err in zip(procs, readers, errs):
            proc.wait()
            reader.join()
            if proc.returncode != 0:
                err.seek(0)
                tail = err.read().strip().splitlines()[-12:]
                user = [ln for ln in tail if ln.startswith("drivefail_core.errors.")]
                if user:  # the same kind of user error as the worker's
                    kind, msg = user[-1][len("drivefail_core.errors."):].split(": ", 1)
                    cls = getattr(errors, kind, DrivefailError)
                    raise (cls if isinstance(cls, type) and issubclass(cls, DrivefailError)
                           else DrivefailError)(msg)
                raise RuntimeError("a drivefail generate worker failed:\n" + "\n".join(tail))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for err in errs:
            err.close()


def _worker_main() -> int:
    job = json.loads(sys.stdin.read())

    def report(n: int) -> None:
        print(f"{_PROGRESS}{int(n)}", flush=True)

    _init_worker(job["osm"], job["regions"], report)
    for task in job["tasks"]:
        _write_drive(tuple(task))
    return 0


def _routable_nodes(net, graph) -> list:
    """The largest strongly connected part of the network; a user error when it is too small."""
    import networkx as nx

    scc = max(nx.strongly_connected_components(graph), key=len) if graph.number_of_nodes() else ()
    span = np.ptp(net.node_xy[list(scc)], axis=0).max() if len(scc) else 0.0
    if len(scc) < 20 or span < 300:
        raise BadDataError(f"{net.osm}: its largest connected drivable network has {len(scc)} "
                           f"nodes spanning {span:.0f} m; expected a town-sized extract "
                           "(at least 20 junction nodes over 300 m)", path=net.osm)
    return sorted(scc)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _split_sizes(drives, splits) -> tuple[int, int, int]:
    """Drives per split: equal thirds of ``drives`` (default 6), or ``splits`` as given."""
    if splits is None:
        drives = 6 if drives is None else drives
        if not isinstance(drives, (int, np.integer)) or drives < 3 or drives % 3:
            raise DrivefailError(f"--drives {drives}: expected a positive multiple of 3 "
                                 "(the drives are split into three equal datasets), or --splits")
        return (int(drives) // 3,) * 3
    try:
        values = [float(str(x).strip()) for x in splits]
    except (TypeError, ValueError):
        values = []
    if len(values) != 3 or min(values) < 1 or any(v != int(v) for v in values):
        raise DrivefailError(f"--splits {splits}: expected three positive drive counts "
                             "(Dataset 1, 2, 3), e.g. 2,2,4")
    sizes = tuple(int(v) for v in values)
    if drives is not None and drives != sum(sizes):
        raise DrivefailError(f"--drives {drives} with --splits {','.join(map(str, sizes))}: the "
                             f"splits add up to {sum(sizes)} drives")
    return sizes


def _assign(ids: list, sizes, seed: int, part: Partition) -> tuple[dict, dict]:
    """Drives → splits (shuffled by the seed); splits → regions (the most drives, the most road)."""
    rng = np.random.default_rng([int(seed), 0x5B11])
    order = [ids[i] for i in rng.permutation(len(ids))]
    cuts = np.cumsum((0,) + tuple(sizes))
    splits = {str(j + 1): sorted(order[cuts[j]:cuts[j + 1]]) for j in range(3)}
    by_size = sorted(range(3), key=lambda j: (-sizes[j], j))
    by_road = sorted(range(3), key=lambda r: (-part.road_km[r], r))
    region = {str(j + 1): r for j, r in zip(by_size, by_road)}
    return splits, region


def _plan(net, seed: int, drives, splits_arg):
    graph = net.graph()
    nodes = _routable_nodes(net, graph)
    part = partition(net, graph, nodes, seed)
    sizes = _split_sizes(drives, splits_arg)
    stem = Path(net.osm).name.split(".")[0].lower().replace(" ", "_") or "osm"
    ids = [f"{stem}-s{seed}-{i:03d}" for i in range(sum(sizes))]
    splits, region = _assign(ids, sizes, seed, part)
    split_of = {d: k for k, v in splits.items() for d in v}
    return part, ids, splits, region, split_of


def _overlap(net, driven: dict, splits: dict) -> dict:
    """Share of Dataset 3's driven road length that Datasets 1 and 2 drove too."""
    length = np.array([np.linalg.norm(np.diff(c, axis=0), axis=1).sum() for c in net.edge_coords])
    key = np.minimum(net.edge_u, net.edge_v) * len(net.node_xy) + np.maximum(net.edge_u, net.edge_v)

    def roads(ids):  # a street's two directions are one road
        es = np.unique(np.concatenate([np.asarray(driven[d], int) for d in ids] + [np.zeros(0, int)]))
        keys, first = np.unique(key[es], return_index=True)
        return dict(zip(keys.tolist(), length[es[first]].tolist()))

    test, train = roads(splits["3"]), roads(splits["1"] + splits["2"])
    total = sum(test.values())
    shared = sum(v for k, v in test.items() if k in train)
    return {"dataset3_road_km": round(total / 1000, 3),
            "also_driven_in_1_2_km": round(shared / 1000, 3),
            "share": round(shared / total, 4) if total else 0.0}


def simulate_dataset(drives=None, minutes: float = 10.0, seed: int = 0, osm=None, splits=None):
    """The signals of the drives :func:`generate_dataset` would write, without rendering.

    Returns ``({drive_id: DataFrame}, splits)``: the same tables as the ``signals.parquet`` files.
    """
    import pandas as pd

    from .network import load_network

    net = load_network(osm)
    part, ids, split_ids, region, split_of = _plan(net, seed, drives, splits)
    _W.update(net=net, graph=net.graph(), regions=part.nodes, region_graphs={})
    tables = {}
    for i, d in enumerate(ids):
        _, fr = _simulate(seed, i, float(minutes), region[split_of[d]])
        tables[d] = pd.DataFrame(fr.table)
    return tables, split_ids


def generate_dataset(out, *, drives: int | None = None, minutes: float = 10.0, seed: int = 0,
                     osm=None, workers: int | None = None, overwrite: bool = False,
                     progress: bool = True, splits=None) -> Path:
    """Simulate ``drives`` drives of ``minutes`` each on the OSM extract ``osm`` into ``out``.

    ``drives`` (default 6) must be a positive multiple of 3 (three equal splits), unless
    ``splits`` gives the drive count of Dataset 1, 2 and 3 (``(2, 2, 4)``; ``drives`` may then be
    left out). Each split
    drives its own area of the network (``regions.py``), so Dataset 3's streets are new to the
    models. Deterministic for a seed whatever the number of ``workers`` (default: all available
    cores). Returns the folder.
    """
    from tqdm import tqdm

    from .network import load_network

    _split_sizes(drives, splits)
    if not (0.05 <= float(minutes) <= 600):
        raise DrivefailError(f"--minutes {minutes}: expected between 0.05 and 600 minutes per drive")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DrivefailError(f"--seed {seed}: expected a non-negative integer")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DrivefailError(f"{out}: exists and is not a folder (expected a new dataset folder)")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise DrivefailError(f"{out}: folder exists and is not empty (choose a new folder, "
                             "or pass overwrite=True)")
    net = load_network(osm)  # parses (or reads the cache) once, before any worker starts
    part, ids, splits_ids, region, split_of = _plan(net, seed, drives, splits)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic.staged_dir(out) as tmp:
        tasks = [(str(tmp / d), d, seed, i, float(minutes), split_of[d], region[split_of[d]])
                 for i, d in enumerate(ids)]
        total = len(ids) * max(8, int(round(minutes * 60 * FPS)))
        workers = max(1, min(int(workers or _cores()), len(ids)))
        t0 = time.perf_counter()
        with tqdm(total=total, unit="frame", desc="generate", disable=not progress,
                  smoothing=0.1) as bar:
            if workers == 1:
                _init_worker(net.osm, part.nodes, bar.update)
                for task in tasks:
                    _write_drive(task)
            else:
                _run_workers(net.osm, part.nodes, tasks, workers, bar)
        driven = {d: json.loads((tmp / d / "drive.json").read_text())["driven_edges"] for d in ids}
        (tmp / "splits.json").write_text(json.dumps(splits_ids, indent=2))
        (tmp / "dataset.json").write_text(json.dumps({
            "source": SOURCE, "seed": int(seed), "drives": len(ids), "minutes": float(minutes),
            "splits": {k: len(v) for k, v in splits_ids.items()},
            "osm": Path(net.osm).name, "attribution": ATTRIBUTION, "fps": FPS,
            "generator_version": GENERATOR_VERSION,
            "partition": {"split": part.split, "regions": len(part.nodes),
                          "region_road_km": part.road_km, "region_of_split": region,
                          **({"note": part.note} if part.note else {})},
            "overlap": _overlap(net, driven, splits_ids),
            "generate_s": round(time.perf_counter() - t0, 2), "workers": workers}, indent=2))
    return out


if __name__ == "__main__":  # a worker process started by generate_dataset
    if sys.argv[1:] == ["--worker"]:
        sys.exit(_worker_main())
    sys.exit("usage: drivefail generate OUT ... (this module runs as a worker only)")
