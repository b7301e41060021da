"""Training as in the paper (§IV-A): the driving model on Dataset 1, its errors on Dataset 2 give
the failure labels, the failure predictor (same RCNet, trunk initialised from the driving model)
on Dataset 2.

Speed: every frame of a dataset is decoded, centre-cropped and resized once into a uint8 cache
(``<out>/cache/``). Batches are built from *contiguous runs* of windows, so B windows of k = 4
frames share about B + 3 frames, and each is encoded once (``RCNet`` takes unique frames + an
index); ``bench/bench_train.py`` measures the gain against encoding 4·B frames.

Robustness: checkpoints are written atomically (temp + ``os.replace``) every ``checkpoint_steps``
and at every epoch end, with the optimizer state; the random state is a pure function of
(seed, rank, step), so ``resume=True`` after a kill ends with the same weights as a run left
alone. ``torchrun --nproc_per_node N -m drivefail_core.cli train ...`` trains with DDP (gloo on
CPU, NCCL on GPUs); each rank takes its share of the batches.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from .drive import Drive
from .errors import DrivefailError
from .models import GRID_T_A, GRID_T_S, K, PAPER_THRESHOLDS, RCNet, load_torchvision_weights

HORIZON = 8  # m: failures predicted over the next 2 s at 4 Hz
FIRST_T = K  # the first row with k past signal samples before it (eq. 1)
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class Preset:
    name: str
    encoder: str  # "small" | "resnet18" | "resnet34"
    resize: int  # side of the square the centre crop is resized to (paper: 240)
    crop: int  # random crop in training, centre crop in evaluation (paper: 224)
    batch_size: int  # windows per step
    run_length: int  # contiguous windows per run inside a batch (frames shared between them)
    lr: float
    epochs: int  # driving model
    failure_epochs: int
    dropout: float
    residual: bool = False  # driving heads predict the change from A_{t-1}, S_{t-1}
    weight_decay: float = 0.0
    checkpoint_steps: int = 200
    threads: int | None = None  # CPU threads (fixed, for reproducibility); None = all cores


PRESETS = {
    # the paper's settings (§III-C): ResNet34 at 224 px, Adam 1e-5, batch 32, 10 epochs. For a GPU.
    "paper": Preset("paper", "resnet34", 240, 224, 32, 8, 1e-5, 10, 10, 0.5,
                    checkpoint_steps=1000),
    # the demo on a laptop CPU: ResNet at width/4, 64 px, a larger step size to learn in minutes
    "cpu": Preset("cpu", "small", 72, 64, 32, 16, 1e-3, 3, 3, 0.3, residual=True,
                  checkpoint_steps=100),
}


def get_preset(name: str, **overrides) -> Preset:
    if name not in PRESETS:
        raise DrivefailError(f"preset {name!r}: expected one of {sorted(PRESETS)}")
    return replace(PRESETS[name], **{k: v for k, v in overrides.items() if v is not None})


# --- frames: decode each video once into a uint8 cache ------------------------------------------

def _square(img: np.ndarray, size: int) -> np.ndarray:
    """Centre crop to a square (270×270 from 480×270), resize to ``size``; HWC → CHW."""
    h, w = img.shape[:2]
    s = min(h, w)
    y, x = (h - s) // 2, (w - s) // 2
    img = cv2.resize(img[y:y + s, x:x + s], (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img.transpose(2, 0, 1))


def _decode_video(drive: Drive, size: int) -> np.ndarray:
    """Each row's frame, decoding ``drive.video_path`` once, front to back."""
    wanted = drive.signals["frame"].to_numpy(np.int64)
    uniq, inverse = np.unique(wanted, return_inverse=True)
    out = np.empty((len(uniq), 3, size, size), np.uint8)
    cap = cv2.VideoCapture(str(drive.video_path))
    if not cap.isOpened():
        raise DrivefailError(f"{drive.video_path}: not a readable video (OpenCV cannot open it)")
    try:
        pos, k = 0, 0
        while k < len(uniq):
            if pos < uniq[k]:
                if not cap.grab():
                    break
            else:
                ok, img = cap.read()
                if not ok:
                    break
                out[k] = _square(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), size)
                k += 1
            pos += 1
    finally:
        cap.release()
    if k < len(uniq):
        raise DrivefailError(f"{drive.video_path}: frame {int(uniq[k])} could not be read "
                             f"(drive {drive.drive_id}); the video is shorter than its signals")
    return out[inverse]


def _cache_key(drive: Drive, size: int) -> str:
    h = hashlib.sha1(f"{drive.drive_id}|{size}|{drive.source}".encode())
    src = drive.video_path or drive.path
    if src is not None and Path(src).exists():
        st = Path(src).stat()
        h.update(f"{Path(src).resolve()}|{st.st_size}|{st.st_mtime_ns}".encode())
    for col in ("frame", "image"):
        if col in drive.signals.columns:
            h.update(drive.signals[col].astype(str).str.cat(sep="|").encode())
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in drive.drive_id)[:60]
    return f"{safe}-{size}-{h.hexdigest()[:12]}.npy"


def drive_frames(drive: Drive, size: int, cache_dir: Path | None) -> np.ndarray:
    """(n_rows, 3, size, size) uint8 for every row of ``drive``, cached in ``cache_dir``."""
    if not drive.has_frames:
        raise DrivefailError(f"drive {drive.drive_id} ({drive.path}): has no video or images; "
                             "the driving model needs camera frames")
    path = Path(cache_dir) / _cache_key(drive, size) if cache_dir is not None else None
    if path is not None and path.is_file():
        try:
            arr = np.load(path, mmap_mode="r")
            if arr.shape == (len(drive), 3, size, size) and arr.dtype == np.uint8:
                return arr
        except (OSError, ValueError):
            pass  # a damaged cache file is rebuilt below
    if drive.video_path is not None and "frame" in drive.signals.columns:
        arr = _decode_video(drive, size)
    else:  # image folders: read in chunks so memory stays bounded
        arr = np.empty((len(drive), 3, size, size), np.uint8)
        for a in range(0, len(drive), 256):
            rows = np.arange(a, min(a + 256, len(drive)))
            for r, img in zip(rows, drive.read_frames(rows)):
                arr[r] = _square(img, size)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, arr)
        os.replace(tmp, path)
    return arr


def load_frames(drives: list[Drive], size: int, cache_dir: Path | None,
                desc: str = "frames") -> list[np.ndarray]:
    """All drives' frame caches (decoding in parallel threads: OpenCV releases the GIL)."""
    from concurrent.futures import ThreadPoolExecutor

    workers = max(1, min(len(drives), os.cpu_count() or 1))
    with ThreadPoolExecutor(workers) as pool, \
            tqdm(total=len(drives), desc=desc, unit="drive", leave=False) as bar:
        futures = [pool.submit(drive_frames, d, size, cache_dir) for d in drives]
        out = []
        for f in futures:
            out.append(f.result())
            bar.update()
    return out


# --- windows and batches ------------------------------------------------------------------------

@dataclass
class Norm:
    """Signal normalisation from Dataset 1 (the paper normalises the CAN signals, λ = 1)."""
    steer_mean: float
    steer_std: float
    speed_mean: float
    speed_std: float

    @classmethod
    def fit(cls, drives: list[Drive]) -> "Norm":
        a = np.concatenate([d.signals["steer_deg"].to_numpy(np.float64) for d in drives])
        s = np.concatenate([d.signals["speed_kmh"].to_numpy(np.float64) for d in drives])
        return cls(float(a.mean()), float(max(a.std(), 1e-3)), float(s.mean()),
                   float(max(s.std(), 1e-3)))


class Windows:
    """The windows t = 4 … n−1 of some drives, their frames and (for the failure predictor)
    labels. ``batch(runs)`` builds one batch from runs (drive index, first t, length)."""

    def __init__(self, drives: list[Drive], frames: list[np.ndarray], norm: Norm,
                 labels: list[dict[str, np.ndarray]] | None = None):
        short = [d.drive_id for d in drives if len(d) <= FIRST_T]
        if short:
            raise DrivefailError(f"drives {short}: need more than {FIRST_T} samples (1 s) each")
        self.drives, self.frames, self.norm, self.labels = drives, frames, norm, labels
        self.steer = [((d.signals["steer_deg"].to_numpy(np.float32) - norm.steer_mean)
                       / norm.steer_std).astype(np.float32) for d in drives]
        self.speed = [((d.signals["speed_kmh"].to_numpy(np.float32) - norm.speed_mean)
                       / norm.speed_std).astype(np.float32) for d in drives]
        self.lengths = [len(d) for d in drives]

    @property
    def n_windows(self) -> int:
        return sum(n - FIRST_T for n in self.lengths)

    def epoch_batches(self, batch_size: int, run_length: int, seed: int, epoch: int):
        """Runs of ``run_length`` consecutive windows at a random phase, shuffled, grouped into
        batches of about ``batch_size`` windows. A pure function of (seed, epoch)."""
        rng = np.random.default_rng([seed, epoch])
        runs = []
        for di, n in enumerate(self.lengths):
            cut = FIRST_T + int(rng.integers(run_length))
            edges = np.unique(np.r_[FIRST_T, np.arange(cut, n, run_length), n])
            runs += [(di, int(a), int(b - a)) for a, b in zip(edges[:-1], edges[1:])]
        runs = [runs[i] for i in rng.permutation(len(runs))]
        per = max(1, batch_size // run_length)
        return [runs[i:i + per] for i in range(0, len(runs), per)]

    def batch(self, runs, crop: int, train: bool, naive: bool = False) -> dict[str, torch.Tensor]:
        """Unique frames of the runs + index (B, 4); ``naive`` repeats frames 4× (for bench)."""
        imgs, idx, steer, speed, ts, dis = [], [], [], [], [], []
        offset = 0
        for di, t0, length in runs:
            t = np.arange(t0, t0 + length)
            win = t[:, None] + np.arange(-K + 1, 1)  # frames t-3 … t
            past = t[:, None] + np.arange(-K, 0)  # signals t-4 … t-1
            if naive:
                imgs.append(self.frames[di][win.ravel()])
                idx.append(offset + np.arange(length * K).reshape(length, K))
                offset += length * K
            else:
                imgs.append(self.frames[di][t0 - K + 1:t0 + length])
                idx.append(offset + win - (t0 - K + 1))
                offset += length + K - 1
            steer.append(self.steer[di][past])
            speed.append(self.speed[di][past])
            ts.append(t)
            dis.append(np.full(length, di))
        frames = torch.from_numpy(np.concatenate(imgs))
        out = {"frames": _crop(frames, crop, train), "idx": torch.from_numpy(np.concatenate(idx)),
               "steer_past": torch.from_numpy(np.concatenate(steer)),
               "speed_past": torch.from_numpy(np.concatenate(speed))}
        t, di = np.concatenate(ts), np.concatenate(dis)
        out["steer"] = torch.from_numpy(np.concatenate([self.steer[d][tt] for d, tt in
                                                        _groups(di, t)]))
        out["speed"] = torch.from_numpy(np.concatenate([self.speed[d][tt] for d, tt in
                                                        _groups(di, t)]))
        if self.labels is not None:
            for key in ("paper", "grid"):
                out[key] = torch.from_numpy(np.concatenate(
                    [self.labels[d][key][tt] for d, tt in _groups(di, t)]).astype(np.float32))
        return out


def _groups(di: np.ndarray, t: np.ndarray):
    """(drive, rows) per contiguous stretch of equal drive index, in order."""
    cuts = np.flatnonzero(np.diff(di)) + 1
    return [(int(d[0]), tt) for d, tt in zip(np.split(di, cuts), np.split(t, cuts))]


def _crop(frames: torch.Tensor, crop: int, train: bool) -> torch.Tensor:
    """Random crop per frame in training (torch RNG), centre crop otherwise."""
    size = frames.shape[-1]
    if crop >= size:
        return frames
    if not train:
        o = (size - crop) // 2
        return frames[..., o:o + crop, o:o + crop].contiguous()
    oy, ox = torch.randint(0, size - crop + 1, (2, frames.shape[0])).tolist()
    return torch.stack([f[:, y:y + crop, x:x + crop] for f, y, x in zip(frames, oy, ox)])


# --- losses -------------------------------------------------------------------------------------

def driving_loss(out, batch, lam: float = 1.0):
    ls = F.mse_loss(out["steer"], batch["steer"])
    lv = F.mse_loss(out["speed"], batch["speed"])
    return ls + lam * lv, {"steer": ls.item(), "speed": lv.item()}


def failure_loss(out, batch):
    pl = out["paper_logits"]
    ce = F.cross_entropy(pl.reshape(-1, 2), batch["paper"].reshape(-1).long())
    bce = F.binary_cross_entropy_with_logits(out["grid_logits"], batch["grid"])
    return ce + bce, {"ce": ce.item(), "bce": bce.item()}


# --- distributed --------------------------------------------------------------------------------

@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed() -> Dist:
    """DDP when launched by torchrun (WORLD_SIZE > 1): gloo on CPU, NCCL on GPUs."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    cuda = torch.cuda.is_available()
    if world <= 1:
        return Dist(device=torch.device("cuda" if cuda else "cpu"))
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if cuda:
        torch.cuda.set_device(local)
    return Dist(dist.get_rank(), dist.get_world_size(),
                torch.device(f"cuda:{local}" if cuda else "cpu"))


def _sum_over_ranks(values: list[float], d: Dist) -> list[float]:
    if d.world == 1:
        return values
    import torch.distributed as dist
    t = torch.tensor(values, dtype=torch.float64, device=d.device)
    dist.all_reduce(t)
    return t.tolist()


def _barrier(d: Dist):
    if d.world > 1:
        import torch.distributed as dist
        dist.barrier()


# --- checkpoints --------------------------------------------------------------------------------

def save_checkpoint(path: Path, state: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise DrivefailError(f"{path}: checkpoint not found (train first: `drivefail train`)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - an unreadable checkpoint is a user-visible error
        raise DrivefailError(f"{path}: not a readable drivefail checkpoint ({e})") from e
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise DrivefailError(f"{path}: not a drivefail checkpoint (version "
                             f"{CHECKPOINT_VERSION} expected)")
    return state


def model_from_checkpoint(state: dict) -> RCNet:
    cfg = state["config"]
    model = RCNet(cfg["encoder"], state["task"], dropout=cfg["dropout"],
                  residual=cfg.get("residual", False))
    model.load_state_dict(state["model"])
    return model


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2), encoding="utf-8")
    os.replace(tmp, path)


def _update_history(out: Path, task: str, history: list, extra: dict | None = None) -> None:
    path = out / "history.json"
    data = json.loads(path.read_text()) if path.is_file() else {}
    data[task] = {"epochs": history, **(extra or {})}
    _write_json(path, data)


# --- the training loop --------------------------------------------------------------------------

def _step_seed(seed: int, rank: int, step: int) -> int:
    return (seed * 1_000_003 + rank * 7_919 + step) % (2 ** 63)


def set_deterministic(threads: int | None = None) -> None:
    torch.use_deterministic_algorithms(True, warn_only=True)
    if threads:
        torch.set_num_threads(threads)


def fit(model: RCNet, data: Windows, *, task: str, preset: Preset, epochs: int, seed: int,
        ckpt: Path, config: dict, resume: bool, extra_state: dict,
        on_step: Callable[[int], None] | None = None,
        progress: Callable[[float], None] | None = None, dist: Dist | None = None) -> list:
    """Adam on ``data``; returns the per-epoch history. Checkpoints go to ``ckpt``."""
    dist = dist or Dist()
    model.to(dist.device)
    net = model
    if dist.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP
        net = DDP(model, device_ids=[dist.device.index] if dist.device.type == "cuda" else None)
    opt = torch.optim.Adam(model.parameters(), lr=preset.lr, weight_decay=preset.weight_decay)
    loss_fn = driving_loss if task == "driving" else failure_loss
    start_epoch, start_step, global_step, history = 0, 0, 0, []
    acc = {"loss": 0.0, "n": 0, "parts": {}, "seconds": 0.0}
    if resume and ckpt.is_file():
        state = load_checkpoint(ckpt)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start_epoch, start_step = state["epoch"], state["step_in_epoch"]
        global_step, history, acc = state["global_step"], state["history"], state["acc"]
        if state.get("complete"):
            return history

    def checkpoint(epoch, step_in_epoch, complete=False):
        if dist.main:
            save_checkpoint(ckpt, {"version": CHECKPOINT_VERSION, "task": task,
                                   "model": model.state_dict(), "optimizer": opt.state_dict(),
                                   "epoch": epoch, "step_in_epoch": step_in_epoch,
                                   "global_step": global_step, "history": history, "acc": acc,
                                   "config": config, "complete": complete, **extra_state,
                                   "rng": torch.get_rng_state()})
        _barrier(dist)

    batches_per_epoch = None
    for epoch in range(start_epoch, epochs):
        batches = data.epoch_batches(preset.batch_size, preset.run_length, seed, epoch)
        per_rank = len(batches) // dist.world
        batches = batches[dist.rank::dist.world][:per_rank]  # equal counts keep DDP in step
        batches_per_epoch = per_rank
        first = start_step if epoch == start_epoch else 0
        net.train()
        bar = tqdm(total=per_rank, initial=first, desc=f"{task} epoch {epoch + 1}/{epochs}",
                   unit="batch", disable=not dist.main, leave=False)
        for i in range(first, per_rank):
            t0 = time.perf_counter()
            torch.manual_seed(_step_seed(seed, dist.rank, global_step))
            b = data.batch(batches[i], preset.crop, train=True)
            b = {k: v.to(dist.device, non_blocking=True) for k, v in b.items()}
            out = net(b["frames"], b["idx"], b["steer_past"], b["speed_past"])
            loss, parts = loss_fn(out, b)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            global_step += 1
            n = len(b["idx"])
            acc["loss"] += loss.item() * n
            acc["n"] += n
            for k, v in parts.items():
                acc["parts"][k] = acc["parts"].get(k, 0.0) + v * n
            acc["seconds"] += time.perf_counter() - t0
            bar.set_postfix(loss=f"{acc['loss'] / acc['n']:.4f}",
                            samples_s=f"{acc['n'] * dist.world / max(acc['seconds'], 1e-9):.0f}")
            bar.update()
            if progress is not None:
                progress((epoch - start_epoch + (i + 1) / per_rank) / max(1, epochs - start_epoch))
            if preset.checkpoint_steps and global_step % preset.checkpoint_steps == 0 \
                    and i + 1 < per_rank:
                checkpoint(epoch, i + 1)
            if on_step is not None:
                on_step(global_step)
        bar.close()
        names = sorted(acc["parts"])
        loss_sum, n_all, *parts = _sum_over_ranks(
            [acc["loss"], acc["n"]] + [acc["parts"][k] for k in names], dist)
        history.append({"epoch": epoch + 1, "loss": loss_sum / max(n_all, 1),
                        **{k: v / max(n_all, 1) for k, v in zip(names, parts)},
                        "samples": int(n_all), "seconds": round(acc["seconds"], 3),
                        "samples_per_s": n_all / max(acc["seconds"], 1e-9),
                        "steps": global_step, "lr": preset.lr})
        acc = {"loss": 0.0, "n": 0, "parts": {}, "seconds": 0.0}
        checkpoint(epoch + 1, 0, complete=epoch + 1 == epochs)
    if batches_per_epoch is None:  # nothing left to do (resumed at the very end)
        checkpoint(epochs, 0, complete=True)
    return history


# --- prediction (Dataset 2 labels, Dataset 3 evaluation) ----------------------------------------

@torch.no_grad()
def predict(model: RCNet, frames: np.ndarray, steer_n: np.ndarray, speed_n: np.ndarray,
            crop: int, *, mc_passes: int = 0, chunk: int = 512,
            device: torch.device | str = "cpu") -> dict[str, np.ndarray]:
    """Outputs for windows t = 4 … n−1 of one drive (rows FIRST_T: of its signals).

    Every frame is encoded once; with ``mc_passes`` T > 0 the driving model also runs T passes
    with dropout on (the FC layers and heads only) over the same encoder features and returns
    ``mc_steer_std``/``mc_speed_std`` in normalised units (= divided by the training-set std).
    """
    model.eval().to(device)
    n = len(frames)
    hidden = []
    for a in range(0, n, chunk):
        x = _crop(torch.from_numpy(np.array(frames[a:a + chunk])), crop, train=False)
        hidden.append(model.visual_hidden(model.encode(x.to(device))))
    hidden = torch.cat(hidden)
    steer_t = torch.from_numpy(np.ascontiguousarray(steer_n, np.float32)).to(device)
    speed_t = torch.from_numpy(np.ascontiguousarray(speed_n, np.float32)).to(device)

    def run_all() -> dict[str, list]:
        res: dict[str, list] = {}
        for a in range(FIRST_T, n, chunk):
            t = torch.arange(a, min(a + chunk, n), device=device)
            lo = a - K + 1
            idx = t[:, None] + torch.arange(-K + 1, 1, device=device) - lo
            past = t[:, None] + torch.arange(-K, 0, device=device)
            out = model.head_pass(hidden[lo:int(t[-1]) + 1], idx, steer_t[past], speed_t[past])
            for k, v in out.items():
                res.setdefault(k, []).append(v.float().cpu())
        return res

    res = {k: torch.cat(v).numpy() for k, v in run_all().items()}
    if model.task == "failure":
        res["paper_prob"] = torch.softmax(torch.from_numpy(res["paper_logits"]), -1)[..., 1].numpy()
        res["grid_prob"] = torch.sigmoid(torch.from_numpy(res["grid_logits"])).numpy()
    if mc_passes and model.task == "driving":
        for m in model.dropout_modules():
            m.train()
        draws = [run_all() for _ in range(mc_passes)]
        model.eval()
        for key in ("steer", "speed"):
            stack = np.stack([torch.cat(d[key]).numpy() for d in draws])
            res[f"mc_{key}_std"] = stack.std(axis=0)
    return res


def driving_predictions(state: dict, drives: list[Drive], frames: list[np.ndarray], *,
                        mc_passes: int = 0, device="cpu", desc="predict") -> list[dict]:
    """Denormalised driving predictions (deg, km/h) for rows FIRST_T: of each drive."""
    model = model_from_checkpoint(state)
    norm = Norm(**state["norm"])
    crop = state["config"]["crop"]
    out = []
    for d, fr in tqdm(list(zip(drives, frames)), desc=desc, unit="drive", leave=False):
        w = Windows([d], [fr], norm)
        r = predict(model, fr, w.steer[0], w.speed[0], crop, mc_passes=mc_passes, device=device)
        p = {"steer_pred_deg": r["steer"] * norm.steer_std + norm.steer_mean,
             "speed_pred_kmh": r["speed"] * norm.speed_std + norm.speed_mean}
        if mc_passes:
            p["mc_score"] = r["mc_steer_std"] + r["mc_speed_std"]
        out.append(p)
    return out


def failure_labels(drive: Drive, steer_pred_deg: np.ndarray, speed_pred_kmh: np.ndarray,
                   paper_thresholds=PAPER_THRESHOLDS, grid_t_a=GRID_T_A, grid_t_s=GRID_T_S,
                   m: int = HORIZON) -> dict[str, np.ndarray]:
    """Labels per signal row (rows < FIRST_T are padding): g_[t,t+m] for each paper threshold
    ``paper`` (n, P) and each grid cell ``grid`` (n, n_a, n_s), cut at the end of the drive."""
    from .metrics import failure_flags, horizon_flags

    sig = drive.signals.iloc[FIRST_T:]
    a, s = sig["steer_deg"].to_numpy(), sig["speed_kmh"].to_numpy()

    def h(ta, ts):
        g = failure_flags(a, steer_pred_deg, s, speed_pred_kmh, ta, ts)
        return np.r_[np.zeros(FIRST_T, bool), horizon_flags(g, m)]

    paper = np.stack([h(ta, ts) for ta, ts in paper_thresholds], axis=1)
    grid = np.stack([np.stack([h(ta, ts) for ts in grid_t_s], axis=1) for ta in grid_t_a], axis=1)
    return {"paper": paper, "grid": grid}


# --- the two stages -----------------------------------------------------------------------------

def _split(drives: dict[str, Drive], splits: dict, key: str) -> list[Drive]:
    ids = splits.get(key) or []
    if not ids:
        raise DrivefailError(f"splits.json: Dataset {key} is empty; the paper's protocol needs "
                             "drives in Datasets 1 (driving), 2 (failure) and 3 (evaluation)")
    missing = [i for i in ids if i not in drives]
    if missing:
        raise DrivefailError(f"splits.json: Dataset {key} names unknown drives {missing[:5]}")
    return [drives[i] for i in ids]


def _config(preset: Preset, seed: int, epochs: int, pretrained) -> dict:
    return {**asdict(preset), "seed": seed, "epochs_run": epochs,
            "pretrained": str(pretrained) if pretrained else None, "k": K, "horizon": HORIZON}


def train_driving(drives: dict[str, Drive], splits: dict, out, *, preset: str | Preset = "cpu",
                  epochs: int | None = None, seed: int = 0, pretrained=None, resume: bool = False,
                  on_step=None, progress=None) -> Path:
    """Train the driving model on Dataset 1; writes ``<out>/driving.pt`` and history.json."""
    preset = get_preset(preset) if isinstance(preset, str) else preset
    out = Path(out)
    dist = setup_distributed()
    set_deterministic(preset.threads)
    epochs = epochs or preset.epochs
    train = _split(drives, splits, "1")
    frames = load_frames(train, preset.resize, out / "cache", desc="frames (Dataset 1)")
    norm = Norm.fit(train)
    data = Windows(train, frames, norm)
    torch.manual_seed(seed)
    model = RCNet(preset.encoder, "driving", dropout=preset.dropout, residual=preset.residual)
    if pretrained:
        load_torchvision_weights(model.encoder, pretrained)
    ckpt = out / "driving.pt"
    config = _config(preset, seed, epochs, pretrained)
    history = fit(model, data, task="driving", preset=preset, epochs=epochs, seed=seed, ckpt=ckpt,
                  config=config, resume=resume, on_step=on_step, progress=progress, dist=dist,
                  extra_state={"norm": asdict(norm), "train_drives": [d.drive_id for d in train]})
    if dist.main:
        _update_history(out, "driving", history, {"config": config})
    return ckpt


def train_failure(drives: dict[str, Drive], splits: dict, out, *, preset: str | Preset = "cpu",
                  epochs: int | None = None, seed: int = 0, resume: bool = False, on_step=None,
                  progress=None) -> Path:
    """Label Dataset 2 with the driving model's failures, train the failure predictor on it
    (trunk from the driving model); writes ``<out>/failure.pt``."""
    from .metrics import mae

    preset = get_preset(preset) if isinstance(preset, str) else preset
    out = Path(out)
    dist = setup_distributed()
    set_deterministic(preset.threads)
    epochs = epochs or preset.failure_epochs
    driving = load_checkpoint(out / "driving.pt")
    if not driving.get("complete"):
        raise DrivefailError(f"{out / 'driving.pt'}: the driving model's training is not finished "
                             "(run `drivefail train --stage driving --resume`)")
    set2 = _split(drives, splits, "2")
    frames = load_frames(set2, preset.resize, out / "cache", desc="frames (Dataset 2)")
    preds = driving_predictions(driving, set2, frames, device=dist.device,
                                desc="driving model on Dataset 2")
    labels = [failure_labels(d, p["steer_pred_deg"], p["speed_pred_kmh"])
              for d, p in zip(set2, preds)]
    norm = Norm(**driving["norm"])
    data = Windows(set2, frames, norm, labels)
    torch.manual_seed(seed + 1)
    model = RCNet(driving["config"]["encoder"], "failure", dropout=preset.dropout)
    model.load_state_dict(model_from_checkpoint(driving).trunk_state_dict(), strict=False)
    a = np.concatenate([d.signals["steer_deg"].to_numpy()[FIRST_T:] for d in set2])
    s = np.concatenate([d.signals["speed_kmh"].to_numpy()[FIRST_T:] for d in set2])
    ap = np.concatenate([p["steer_pred_deg"] for p in preds])
    sp = np.concatenate([p["speed_pred_kmh"] for p in preds])
    pos = np.concatenate([lab["paper"][FIRST_T:] for lab in labels]).mean(axis=0)
    label_info = {"dataset2_mae": {"steer_deg": mae(a, ap), "speed_kmh": mae(s, sp)},
                  "dataset2_hazard_rate": {f"{ta:g}/{ts:g}": float(r) for (ta, ts), r in
                                           zip(PAPER_THRESHOLDS, pos)}}
    config = {**_config(preset, seed, epochs, driving["config"].get("pretrained")),
              "encoder": driving["config"]["encoder"], "resize": driving["config"]["resize"],
              "crop": driving["config"]["crop"]}
    ckpt = out / "failure.pt"
    history = fit(model, data, task="failure", preset=replace(preset, crop=config["crop"]),
                  epochs=epochs, seed=seed + 1, ckpt=ckpt, config=config, resume=resume,
                  on_step=on_step, progress=progress, dist=dist,
                  extra_state={"norm": driving["norm"], "labels": label_info,
                               "paper_thresholds": [list(t) for t in PAPER_THRESHOLDS],
                               "grid_t_a": list(GRID_T_A), "grid_t_s": list(GRID_T_S),
                               "train_drives": [d.drive_id for d in set2]})
    if dist.main:
        _update_history(out, "failure", history, {"config": config, **label_info})
    return ckpt


def train_cli(args) -> int:
    from .sources import load_dataset

    drives, splits = load_dataset(args.dataset)
    preset = get_preset(args.preset)
    if args.stage in ("driving", "both"):
        train_driving(drives, splits, args.out, preset=preset, epochs=args.epochs, seed=args.seed,
                      pretrained=args.pretrained, resume=args.resume)
    if args.stage in ("failure", "both"):
        train_failure(drives, splits, args.out, preset=preset, epochs=args.epochs, seed=args.seed,
                      resume=args.resume)
    if int(os.environ.get("RANK", "0")) == 0:
        hist = json.loads((Path(args.out) / "history.json").read_text())
        for task, h in hist.items():
            last = h["epochs"][-1] if h["epochs"] else {}
            print(f"{task}: {len(h['epochs'])} epochs, last loss {last.get('loss', math.nan):.4f}, "
                  f"{last.get('samples_per_s', math.nan):.1f} samples/s → {Path(args.out)}")
    return 0
