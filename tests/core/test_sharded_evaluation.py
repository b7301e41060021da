"""`torchrun … -m drivefail_core.cli evaluate` on 2 CPU processes (gloo) writes the same run as
one process: the same frames, bit for bit, and the same metrics.json (docs/models.md)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from drivefail_core import open_run, training
from drivefail_core.sharding import Shards
from drivefail_core.sources import load_dataset
from drivefail_core.testing import make_tiny_dataset, tiny_preset

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("sharded")
    ds = make_tiny_dataset(root / "ds", n_drives=9, n=40)  # 3 drives in Dataset 3
    drives, splits = load_dataset(ds)
    training.train_driving(drives, splits, root / "models", preset=tiny_preset())
    training.train_failure(drives, splits, root / "models", preset=tiny_preset())
    return root, ds


def _evaluate(trained, data_root: Path, nproc: int) -> subprocess.CompletedProcess:
    root, ds = trained
    launch = ([sys.executable, "-m", "torch.distributed.run", "--standalone",
               "--nproc_per_node", str(nproc)] if nproc > 1 else [sys.executable])
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    r = subprocess.run(launch + ["-m", "drivefail_core.cli", "--data-root", str(data_root),
                                 "evaluate", str(ds), "--models", str(root / "models"),
                                 "--run-id", "d3", "--mc-passes", "3"],
                       capture_output=True, text=True, timeout=300, env=env, cwd=REPO)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def test_two_gloo_processes_write_the_run_of_one(trained, tmp_path):
    one = _evaluate(trained, tmp_path / "one", 1)
    two = _evaluate(trained, tmp_path / "two", 2)
    a, b = open_run("d3", data_root=tmp_path / "one"), open_run("d3", data_root=tmp_path / "two")
    # each rank wrote its own partitions; the commit made them one run
    assert [p.name for p in a.frame_files] == ["part-00000-00000.parquet"]
    assert [p.name for p in b.frame_files] == ["part-00000-00000.parquet", "part-00001-00000.parquet"]
    assert len(b.frames["drive_id"].unique()) == 3
    assert set(b.read_columns(["drive_id"]).column("drive_id").to_pylist()[:1]) <= {"tiny2"}
    pd.testing.assert_frame_equal(a.frames, b.frames, check_exact=True)
    assert (a.path / "metrics.json").read_text() == (b.path / "metrics.json").read_text()
    meta_a, meta_b = (json.loads((r.path / "run.json").read_text()) for r in (a, b))
    meta_a.pop("created"), meta_b.pop("created")
    assert meta_a == meta_b
    assert sorted(p.name for p in (b.path / "media").iterdir()) == \
        sorted(p.name for p in (a.path / "media").iterdir())
    assert one.stdout.count("MAE steering") == two.stdout.count("MAE steering") == 1  # rank 0


def test_blocks_are_contiguous_balanced_and_cover_every_drive():
    sizes = [100, 10, 10, 10, 100, 50]
    for world in (1, 2, 3, 4, 8):
        blocks = [Shards(r, world).block(sizes) for r in range(world)]
        assert blocks[0].start == 0 and blocks[-1].stop == len(sizes)
        assert all(x.stop == y.start for x, y in zip(blocks, blocks[1:]))
    two = [Shards(r, 2).block(sizes) for r in range(2)]
    assert [sum(sizes[b]) for b in two] == [130, 150]
    assert Shards().block([]) == slice(0, 0)


SHARDED_WRITE = """
import sys
import numpy as np, pandas as pd
import torch.distributed as dist
from drivefail_core.errors import DrivefailError
from drivefail_core.runs import write_run_sharded
from drivefail_core.sharding import Shards
from drivefail_core.testing import synthetic_frames, synthetic_heads

dist.init_process_group("gloo")
rank, world = dist.get_rank(), dist.get_world_size()
frames = synthetic_frames(800, n_drives=4, seed=1, grid=False)
ids = list(pd.unique(frames["drive_id"]))
block = Shards(rank, world).block([int((frames["drive_id"] == d).sum()) for d in ids])
mine = frames[frames["drive_id"].isin(ids[block])].copy()
if sys.argv[2] == "bad" and rank == 1:
    mine.iloc[3, mine.columns.get_loc("steer_deg")] = np.nan
meta = {"source": "test", "hazard_heads": synthetic_heads(grid=False)} if rank == 0 else None
try:
    write_run_sharded(sys.argv[1], "s", mine, meta, None, Shards(rank, world))
    print(f"rank {rank} ok")
except DrivefailError as e:
    print(f"rank {rank} error: {e}")
dist.destroy_process_group()
"""


def _sharded_write(tmp_path, mode: str) -> str:
    script = tmp_path / "write.py"
    script.write_text(SHARDED_WRITE)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                        "--nproc_per_node", "2", str(script), str(tmp_path / "data"), mode],
                       capture_output=True, text=True, timeout=300, env=env, cwd=REPO)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_a_failing_rank_leaves_the_previous_run_and_no_half_run(tmp_path):
    from drivefail_core import compute_metrics
    from drivefail_core.testing import synthetic_frames

    out = _sharded_write(tmp_path, "good")
    assert "rank 0 ok" in out and "rank 1 ok" in out
    run = open_run("s", data_root=tmp_path / "data")
    assert [p.name for p in run.frame_files] == ["part-00000-00000.parquet", "part-00001-00000.parquet"]
    pd.testing.assert_frame_equal(run.frames, synthetic_frames(800, n_drives=4, seed=1, grid=False))
    assert compute_metrics(run.frames, run.meta) == run.metrics
    before = (run.path / "metrics.json").read_text()

    out = _sharded_write(tmp_path, "bad")  # rank 1's frames have a NaN: rank 0's check refuses
    assert "rank 0 error:" in out and "steer_deg" in out and "rank 1 error:" in out
    assert (run.path / "metrics.json").read_text() == before  # the previous version stays
    assert sorted(p.name for p in (tmp_path / "data" / "runs").iterdir()) == ["s"]  # no temp left
