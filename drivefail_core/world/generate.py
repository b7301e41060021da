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
from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import DrivefailError
from .driver import FPS, LEAD_NONE_M, STEER_RATIO, WHEELBASE_M, simulate

SOURCE = "drivefail-world"
GENERATOR_VERSION = 1
ATTRIBUTION = "Map data © OpenStreetMap contributors, ODbL (openstreetmap.org/copyright)"

_W: dict = {}  # per-process world: network, graph, route nodes, camera, progress callback
_PROGRESS = "drivefail-progress "


def _init_worker(osm, counter=None) -> None:
    import cv2
    import networkx as nx

    from .camera import Camera
    from .network import load_network

    cv2.setNumThreads(1)  # one drive per core; OpenCV's own threads would only contend
    net = load_network(osm)
    graph = net.graph()
    nodes = sorted(max(nx.strongly_connected_components(graph), key=len))
    _W.update(net=net, graph=graph, nodes=nodes, camera=Camera(net), counter=counter)


def _tick(n: int) -> None:
    c = _W.get("counter")
    if c is not None:
        c(n)


def drive_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(index), 0xD21FE])


def _write_drive(task: tuple) -> dict:
    import cv2
    import pandas as pd

    folder, drive_id, seed, index, minutes = task
    net, camera = _W["net"], _W["camera"]
    rng = drive_rng(seed, index)
    path, fr = simulate(net, _W["graph"], _W["nodes"], minutes, rng)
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
            writer.write(camera.render(fr.pose[i], fr.objects[i], light=fr.light[i],
                                       rain=bool(fr.rain[i]), glare=float(fr.glare[i]),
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
        meta = {
            "drive_id": drive_id,
            "fps": FPS,
            "source": SOURCE,
            "seed": int(seed),
            "drive_index": int(index),
            "osm": Path(net.osm).name,
            "attribution": ATTRIBUTION,
            "frames": int(n),
            "duration_s": float(n / FPS),
            "route_km": round(float(path.length_m) / 1000, 3),
            "conditions": {"light": light, "weather": weather},
            "camera": {"width": W, "height": H, "focal_px": 330.0, "height_m": 1.4},
            "vehicle": {"wheelbase_m": WHEELBASE_M, "steer_ratio": STEER_RATIO},
            "scene_lead_dist_m_none": LEAD_NONE_M,
            "generator_version": GENERATOR_VERSION,
        }
        (tmp / "drive.json").write_text(json.dumps(meta, indent=2))
    return meta


def _run_workers(osm: str, tasks: list, workers: int, bar) -> None:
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
            job = json.dumps({"osm": str(osm), "tasks": tasks[j::workers]})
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
                user = [ln for ln in tail if ln.startswith("drivefail_core.errors.DrivefailError")]
                if user:
                    raise DrivefailError(user[-1].split(": ", 1)[-1])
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

    _init_worker(job["osm"], report)
    for task in job["tasks"]:
        _write_drive(tuple(task))
    return 0


def _check_routable(net) -> None:
    import networkx as nx

    graph = net.graph()
    scc = max(nx.strongly_connected_components(graph), key=len) if graph.number_of_nodes() else ()
    span = np.ptp(net.node_xy[list(scc)], axis=0).max() if len(scc) else 0.0
    if len(scc) < 20 or span < 300:
        raise DrivefailError(f"{net.osm}: its largest connected drivable network has {len(scc)} "
                             f"nodes spanning {span:.0f} m; expected a town-sized extract "
                             "(at least 20 junction nodes over 300 m)")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def generate_dataset(out, *, drives: int = 6, minutes: float = 10.0, seed: int = 0,
                     osm=None, workers: int | None = None, overwrite: bool = False,
                     progress: bool = True) -> Path:
    """Simulate ``drives`` drives of ``minutes`` each on the OSM extract ``osm`` into ``out``.

    ``drives`` must be a positive multiple of 3 (three equal splits). Deterministic for a seed
    whatever the number of ``workers`` (default: all available cores). Returns the folder.
    """
    from tqdm import tqdm

    from .network import load_network

    if not isinstance(drives, (int, np.integer)) or drives < 3 or drives % 3:
        raise DrivefailError(f"--drives {drives}: expected a positive multiple of 3 "
                             "(the drives are split into three equal datasets)")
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
    _check_routable(net)
    stem = Path(net.osm).name.split(".")[0].lower().replace(" ", "_") or "osm"
    ids = [f"{stem}-s{seed}-{i:03d}" for i in range(drives)]
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic.staged_dir(out) as tmp:
        tasks = [(str(tmp / d), d, seed, i, float(minutes)) for i, d in enumerate(ids)]
        total = drives * max(8, int(round(minutes * 60 * FPS)))
        workers = max(1, min(int(workers or _cores()), drives))
        t0 = time.perf_counter()
        with tqdm(total=total, unit="frame", desc="generate", disable=not progress,
                  smoothing=0.1) as bar:
            if workers == 1:
                _init_worker(net.osm, bar.update)
                for task in tasks:
                    _write_drive(task)
            else:
                _run_workers(net.osm, tasks, workers, bar)
        rng = np.random.default_rng([int(seed), 0x5B11])
        order = [ids[i] for i in rng.permutation(drives)]
        k = drives // 3
        splits = {str(j + 1): sorted(order[j * k:(j + 1) * k]) for j in range(3)}
        (tmp / "splits.json").write_text(json.dumps(splits, indent=2))
        (tmp / "dataset.json").write_text(json.dumps({
            "source": SOURCE, "seed": int(seed), "drives": int(drives), "minutes": float(minutes),
            "osm": Path(net.osm).name, "attribution": ATTRIBUTION, "fps": FPS,
            "generator_version": GENERATOR_VERSION,
            "generate_s": round(time.perf_counter() - t0, 2), "workers": workers}, indent=2))
    return out


if __name__ == "__main__":  # a worker process started by generate_dataset
    if sys.argv[1:] == ["--worker"]:
        sys.exit(_worker_main())
    sys.exit("usage: drivefail generate OUT ... (this module runs as a worker only)")
