"""The demo, end to end and offline: generate the embedded dataset, train the driving model (and
the ensemble members the preset asks for), the failure predictor and its signals-only ablation
(``cpu`` preset), evaluate on Dataset 3, write the run ``demo``.

Idempotent: each step is skipped when its output exists, is complete and was made from the
current input (a stamp chain: dataset → models → run); ``force=True`` rebuilds everything.
The app calls :func:`build_demo` with a ``progress(stage, fraction)`` callback.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Callable

from . import atomic
from .errors import DrivefailError, IncompleteError, NotFoundError

# as the `drivefail` command does (cli.py): waiting OpenMP threads yield their core instead of
# spinning, or training on a shared machine runs 10-30x slower. Read when torch loads, which
# this module does only inside build_demo: in the app too, unless torch was loaded before.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

RUN_ID = "demo"
DEMO_DATASET = {"drives": 9, "minutes": 10.0, "seed": 0, "splits": [2, 2, 5]}  # 21,600 frames at 4 Hz
DEMO_PRESET = "cpu"
DEMO_MC_PASSES = 20
STAMP = ".drivefail-demo.json"
# share of the total time each stage takes on a laptop CPU: drives the overall progress bar
STAGES = (("generate", 0.1), ("driving", 0.25), ("ensemble", 0.3), ("failure", 0.15),
          ("signals", 0.05), ("evaluate", 0.15))

Progress = Callable[[str, float], None]


def _stamp_of(obj) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _read_stamp(folder: Path) -> dict | None:
    try:
        return json.loads((folder / STAMP).read_text())
    except (OSError, ValueError):
        return None


def _write_stamp(folder: Path, obj: dict) -> None:
    atomic.write_json(folder / STAMP, obj)


def _damaged(e: DrivefailError) -> DrivefailError:
    """A demo output that exists but cannot be used (``e`` names the file): rebuilding is the
    user's call, as it may take minutes, so say how instead of silently redoing it."""
    err = type(e)(f"{e}; `drivefail demo --force` rebuilds the demo")
    err.__dict__.update(vars(e))  # keep path / column / row
    return err


class _Stages:
    """Maps each stage's own 0–1 progress onto the overall fraction and prints stage lines."""

    def __init__(self, progress: Progress | None, verbose: bool):
        self.progress, self.verbose = progress, verbose
        self.start = {}
        acc = 0.0
        for name, w in STAGES:
            self.start[name] = (acc, w)
            acc += w
        self.t0 = time.perf_counter()

    def __call__(self, stage: str, label: str, f: float) -> None:
        a, w = self.start[stage]
        if self.progress is not None:
            self.progress(label, min(1.0, a + w * max(0.0, min(1.0, f))))

    def say(self, msg: str) -> None:
        if self.verbose:
            print(f"[demo {time.perf_counter() - self.t0:6.1f} s] {msg}", flush=True)


def _generate(folder: Path) -> None:
    from .world.generate import generate_dataset

    generate_dataset(folder, drives=DEMO_DATASET["drives"], minutes=DEMO_DATASET["minutes"],
                     seed=DEMO_DATASET["seed"], osm=None, workers=None, overwrite=True,
                     splits=DEMO_DATASET.get("splits"))


def _dataset(root: Path, force: bool, st: _Stages) -> dict:
    """The demo dataset in ``root``; regenerated when missing, invalid or ``force``."""
    from .sources import load_dataset

    want = {"generator": DEMO_DATASET}
    have = _read_stamp(root)
    if not force and have is not None and have.get("generator") == DEMO_DATASET:
        try:
            drives, splits = load_dataset(root)
            st.say(f"dataset: {root} exists ({len(drives)} drives), skipped")
            st("generate", "dataset ready", 1.0)
            return {**have, "drives": drives, "splits": splits}
        except NotFoundError as e:  # a part went missing: make it again
            st.say(f"dataset: {root} is not complete ({e}); generating it again")
        except DrivefailError as e:
            raise _damaged(e) from e
    st.say(f"dataset: generating {DEMO_DATASET['drives']} drives × {DEMO_DATASET['minutes']:g} min "
           f"into {root}")
    st("generate", "generating the demo drives", 0.0)
    (root / STAMP).unlink(missing_ok=True)  # the stamp is written last: it marks completion
    done = threading.Event()

    def watch():  # the generator builds drives in a hidden folder beside root; count them
        while not done.wait(0.5):
            n = sum(1 for c in root.parent.glob(f".{root.name}.partial-*/*")
                    if c.is_dir() and not c.name.startswith("."))
            st("generate", f"generating the demo drives ({n}/{DEMO_DATASET['drives']})",
               0.95 * n / DEMO_DATASET["drives"])

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        _generate(root)  # atomic: the dataset folder appears (or is replaced) only when complete
    finally:
        done.set()
        watcher.join()
    splits = json.loads((root / "splits.json").read_text())
    stamp = {**want, "stamp": _stamp_of([want, splits, time.time()])}
    _write_stamp(root, stamp)
    drives, splits = load_dataset(root)
    st("generate", "dataset ready", 1.0)
    return {**stamp, "drives": drives, "splits": splits}


def _models_want(dataset_stamp: str, seed: int) -> dict:
    """What the demo's models are made from: the dataset, every setting of the preset, the seed."""
    from dataclasses import asdict

    from .training import get_preset

    return {"dataset": dataset_stamp, "preset": _stamp_of(asdict(get_preset(DEMO_PRESET))),
            "seed": seed}


def _models(folder: Path, ds: dict, force: bool, seed: int, st: _Stages) -> str:
    from functools import partial

    from .training import (ensemble_names, get_preset, load_checkpoint, train_driving,
                           train_failure)

    want = _models_want(ds["stamp"], seed)
    have = _read_stamp(folder) or {}
    if force or {k: have.get(k) for k in want} != want:
        shutil.rmtree(folder, ignore_errors=True)  # stale: made from another dataset/preset
    folder.mkdir(parents=True, exist_ok=True)
    _write_stamp(folder, {**want, "complete": False})

    def done(name):  # False: train it (a partial checkpoint resumes); damaged: the user decides
        try:
            return bool(load_checkpoint(folder / name).get("complete"))
        except NotFoundError:
            return False
        except DrivefailError as e:
            raise _damaged(e) from e

    members = ensemble_names(get_preset(DEMO_PRESET).ensemble)
    jobs = [("driving", "driving.pt", train_driving, "training the driving model (Dataset 1)")]
    jobs += [("ensemble", f"{name}.pt", partial(train_driving, member=k),
              f"training ensemble member {k} of {len(members) - 1} (Dataset 1)")
             for k, name in enumerate(members) if k]
    jobs += [("failure", "failure.pt", train_failure,
              "training the failure predictor (Dataset 2)"),
             ("signals", "failure-signals.pt", partial(train_failure, camera=False),
              "training the signals-only failure predictor (Dataset 2)")]
    n_ensemble = len(members) - 1
    for i, (stage, name, fn, label) in enumerate(jobs):
        k = i - 1 if stage == "ensemble" else 0  # ensemble members share their stage's bar

        def tell(f, s=stage, lab=label, k=k):
            st(s, lab, (k + f) / n_ensemble if s == "ensemble" else f)

        if done(name):
            st.say(f"{stage}: {folder / name} is complete, skipped")
        else:
            st.say(label)
            fn(ds["drives"], ds["splits"], folder, preset=DEMO_PRESET, seed=seed, resume=True,
               progress=tell)
        tell(1.0)
    stamp = _stamp_of([want, (folder / "history.json").read_text()])
    _write_stamp(folder, {**want, "complete": True, "stamp": stamp})
    return stamp


def variant_names(seed: int = 0) -> tuple[str, str]:
    """(run id, models folder) of the demo trained with ``seed``: ``demo`` and ``demo-models``
    for seed 0, ``demo-s<seed>`` and ``demo-models-s<seed>`` otherwise — a second variant on the
    same drives, for the app's run comparison."""
    return (RUN_ID, "demo-models") if int(seed) == 0 else (f"{RUN_ID}-s{int(seed)}",
                                                           f"demo-models-s{int(seed)}")


def _current_run(data_root: Path, run_id: str = RUN_ID):
    """The demo run, or None when it is missing or partial (then it is evaluated again)."""
    from .runs import open_run

    if not (data_root / "runs" / run_id).exists():  # not yet written: nothing is wrong
        return None
    try:
        return open_run(run_id, data_root=data_root)
    except (NotFoundError, IncompleteError):
        return None
    except DrivefailError as e:
        raise _damaged(e) from e


def build_demo(data_root="data", force: bool = False, progress: Progress | None = None, *,
               seed: int = 0, verbose: bool = True) -> Path:
    """Generate ``<data_root>/demo-dataset/``, train into ``<data_root>/demo-models/``, evaluate
    into run ``demo`` (``<data_root>/runs/demo/``); return the run folder. A ``seed`` other than
    0 trains and evaluates a variant on the same dataset (:func:`variant_names`).

    ``progress(stage_label, fraction)`` is called with the overall fraction done (0–1).
    Steps whose outputs are complete and current are skipped; ``force`` rebuilds all of them.
    """
    from .evaluation import evaluate

    data_root = Path(data_root)
    st = _Stages(progress, verbose)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if load > 0.5 * (cores or 1):  # say why it may take longer than the few minutes promised
        st.say(f"note: the CPUs are busy (load average {load:.1f} on {cores} cores): "
               "the demo will take longer than on an idle machine")
    ds = _dataset(data_root / "demo-dataset", force, st)
    run_id, models = variant_names(seed)
    models_stamp = _models(data_root / models, ds, force, seed, st)
    run = None if force else _current_run(data_root, run_id)
    if run is not None and run.meta.get("config", {}).get("demo_stamp") == models_stamp:
        st.say(f"run: {run.path} is current, skipped")
        st("evaluate", "run ready", 1.0)
        return Path(run.path)
    st.say(f"evaluating on Dataset 3 ({DEMO_MC_PASSES} MC-dropout passes)")
    path = evaluate(ds["drives"], ds["splits"], data_root / models, data_root,
                    run_id=run_id, source="demo", mc_passes=DEMO_MC_PASSES,
                    config_extra={"demo_stamp": models_stamp, "demo_dataset": DEMO_DATASET},
                    progress=lambda lab, f: st("evaluate", f"evaluating: {lab}", f))
    # the decoded-frame cache (~220 MB) only speeds up training and evaluation: free the disk
    shutil.rmtree(data_root / models / "cache", ignore_errors=True)
    st.say(f"run written: {path}  (see it: `drivefail report {run_id}`, `streamlit run app.py`)")
    return path
