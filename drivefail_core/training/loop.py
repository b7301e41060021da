"""The training loop: losses, DDP, checkpoints, reproducible randomness, and ``fit``.

Robustness: a checkpoint is written atomically every ``checkpoint_steps`` and at every epoch end,
with the optimizer state; the random state is a pure function of (seed, rank, step), so
``resume=True`` after a kill ends with the same weights as a run left alone.

Validation: with a validation part (``val``), every epoch ends with its loss there; the weights of
the best epoch are what the finished checkpoint holds, and ``preset.patience`` epochs without a
better one stop the training early.
``torchrun --nproc_per_node N -m drivefail_core.cli train ...`` trains with DDP (gloo on CPU,
NCCL on GPUs); each rank takes an equal share of the batches.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from .. import atomic
from ..errors import BadDataError, IncompleteError
from ..models import RCNet, load_torch_file
from .config import Preset
from .data import Windows

CHECKPOINT_VERSION = 1  # model_config was added without a bump: older checkpoints still load


# --- losses -------------------------------------------------------------------------------------

def driving_loss(out, batch, lam: float = 1.0, future_weight: float = 1.0):
    """L2 on steering and speed; with a future head (``RCNetConfig.future_steps``) plus
    ``future_weight`` × its L2 on the asinh-scaled changes (part ``future``)."""
    ls = F.mse_loss(out["steer"], batch["steer"])
    lv = F.mse_loss(out["speed"], batch["speed"])
    loss, parts = ls + lam * lv, {"steer": ls.item(), "speed": lv.item()}
    if "future" in out:
        lf = F.mse_loss(out["future"], batch["future"])
        loss, parts["future"] = loss + future_weight * lf, lf.item()
    return loss, parts


def _head_ce(logits, y, pos_weight=None):
    ce = F.cross_entropy(logits.reshape(-1, 2), y.reshape(-1).long(), reduction="none").view_as(y)
    if pos_weight is not None:
        ce = ce * (1 + y * (pos_weight - 1))
    return ce.mean()


def failure_loss(out, batch, pos_weight: dict | None = None):
    """CE per paper head + BCE over the grid cells (+ CE per "now" and "onset" head, when the
    model has them). ``pos_weight`` {"paper": (P,), "grid": (n_a, n_s), "now": (P,)} multiplies the loss of
    each positive (class-balanced: negatives / positives)."""
    pw = pos_weight or {}
    ce = _head_ce(out["paper_logits"], batch["paper"], pw.get("paper"))
    bce = F.binary_cross_entropy_with_logits(out["grid_logits"], batch["grid"],
                                             pos_weight=pw.get("grid"))
    parts = {"ce": ce.item(), "bce": bce.item()}
    loss = ce + bce
    for key in ("now", "onset"):  # the optional heads for a failure / a fresh onset at t
        if f"{key}_logits" in out:
            part = _head_ce(out[f"{key}_logits"], batch[key], pw.get(key))
            loss, parts[key] = loss + part, part.item()
    return loss, parts


def positive_weights(labels: dict[str, torch.Tensor], cap: float = 50.0) -> dict:
    """Class-balancing weights from training labels {"paper": (N, P), "grid": (N, n_a, n_s),
    …}: negatives / positives per head and cell, between 1 and ``cap``."""
    def w(y):
        pos = y.float().mean(0)
        return ((1 - pos) / pos.clamp_min(1e-6)).clamp(1.0, cap)
    return {k: w(v) for k, v in labels.items()}


LOSSES = {"driving": driving_loss, "failure": failure_loss}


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


# --- checkpoints and history.json ---------------------------------------------------------------

def save_checkpoint(path: Path, state: dict) -> None:
    atomic.write_with(path, lambda p: torch.save(state, p))


def load_checkpoint(path: Path, *, complete: bool = False) -> dict:
    """A checkpoint's state. NotFoundError when missing, BadDataError when unreadable or not
    ours; with ``complete=True`` IncompleteError when its training has not finished."""
    path = Path(path)
    state = load_torch_file(path, "drivefail checkpoint",
                            " (train first: `drivefail train`)")
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise BadDataError(f"{path}: not a drivefail checkpoint (version "
                           f"{CHECKPOINT_VERSION} expected)", path=path)
    if complete and not state.get("complete"):
        raise IncompleteError(f"{path}: training not finished "
                              "(continue it with `drivefail train --resume`)")
    return state


def read_history(folder: Path) -> dict:
    """``<folder>/history.json`` ({} before any training)."""
    path = Path(folder) / "history.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def update_history(folder: Path, task: str, history: list, extra: dict | None = None) -> None:
    data = read_history(folder)
    data[task] = {"epochs": history, **(extra or {})}
    atomic.write_text(Path(folder) / "history.json", json.dumps(data, indent=2))


# --- reproducible randomness --------------------------------------------------------------------

def _step_seed(seed: int, rank: int, step: int) -> int:
    return (seed * 1_000_003 + rank * 7_919 + step) % (2 ** 63)


def set_deterministic(threads: int | None = None) -> None:
    torch.use_deterministic_algorithms(True, warn_only=True)
    if threads:
        torch.set_num_threads(threads)


# --- the loop -----------------------------------------------------------------------------------

def _new_acc() -> dict:
    """Running sums of the current epoch (kept in checkpoints, so a resumed epoch counts all)."""
    return {"loss": 0.0, "n": 0, "parts": {}, "seconds": 0.0}


def _forward(net, b: dict):
    """The model on a batch: frames, cached encoder features, or (signals only) neither."""
    return net(b.get("frames"), b.get("idx"), b["steer_past"], b["speed_past"],
               features=b.get("features"))


@torch.no_grad()
def validation_loss(model: RCNet, val: Windows, loss_fn, crop: int, device,
                    dist: Dist | None = None) -> dict:
    """The mean loss (and its parts) over every window of ``val``, in evaluation mode; under
    DDP, over the windows of every rank (each holds its own drives), the same on all ranks."""
    dist = dist or Dist()
    was_training = model.training
    model.eval()
    total, n, parts = 0.0, 0, {}
    for runs in val.eval_batches(256):
        b = {k: v.to(device) for k, v in val.batch(runs, crop, train=False).items()}
        loss, p = loss_fn(_forward(model, b), b)
        m = len(b["steer_past"])
        total, n = total + loss.item() * m, n + m
        for k, v in p.items():
            parts[k] = parts.get(k, 0.0) + v * m
    model.train(was_training)
    names = sorted(parts)
    if dist.world > 1:  # a rank without a window knows no part: the union of every rank's
        import torch.distributed as tdist
        every = [None] * dist.world
        tdist.all_gather_object(every, names)
        names = sorted(set().union(*every))
    total, n, *sums = _sum_over_ranks([total, float(n)] + [parts.get(k, 0.0) for k in names],
                                      dist)
    return {"val_loss": total / max(n, 1), **{f"val_{k}": v / max(n, 1) for k, v in zip(names, sums)}}


def _min_over_ranks(value: int, d: Dist) -> int:
    if d.world == 1:
        return value
    import torch.distributed as dist
    t = torch.tensor([value], dtype=torch.int64, device=d.device)
    dist.all_reduce(t, op=dist.ReduceOp.MIN)
    return int(t.item())


def fit(model: RCNet, data: Windows, *, task: str, preset: Preset, epochs: int, seed: int,
        ckpt: Path, config: dict, resume: bool, extra_state: dict, val: Windows | None = None,
        val_key: str = "val_loss", loss: Callable | None = None,
        on_step: Callable[[int], None] | None = None,
        progress: Callable[[float], None] | None = None, dist: Dist | None = None) -> list:
    """Adam on ``data`` (the parameters that require grad); returns the per-epoch history.
    Checkpoints go to ``ckpt``; with ``val``, the weights of the epoch with the lowest
    ``val_key`` (``val_loss``, ``val_<part>`` of the loss, or a sum ``val_a+val_b``) are kept
    (see above)."""
    dist = dist or Dist()
    model.to(dist.device)
    net = model
    if dist.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP
        net = DDP(model, device_ids=[dist.device.index] if dist.device.type == "cuda" else None)
    # fused: one kernel for all parameters (on a CPU the step costs a fifth of the loop's)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=preset.lr,
                           weight_decay=preset.weight_decay, fused=True)
    loss_fn = loss or LOSSES[task]
    # under DDP each rank validates its own drives: validate when any rank has a window
    validate = val is not None and _sum_over_ranks([float(val.n_windows)], dist)[0] > 0

    # start from scratch, or where the last checkpoint left off
    start_epoch, start_step, global_step, history, acc = 0, 0, 0, [], _new_acc()
    best = None  # {"epoch", "val_loss", "key", "model"}: the best epoch so far
    if resume and ckpt.is_file():
        state = load_checkpoint(ckpt)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start_epoch, start_step = state["epoch"], state["step_in_epoch"]
        global_step, history, acc = state["global_step"], state["history"], state["acc"]
        best = state.get("best")
        if state.get("complete"):
            return history

    def checkpoint(epoch, step_in_epoch, complete=False):
        if dist.main:
            kept = best if not complete or best is None else \
                {k: v for k, v in best.items() if k != "model"}  # "model" holds it by then
            save_checkpoint(ckpt, {"version": CHECKPOINT_VERSION, "task": task,
                                   "model_config": asdict(model.config),
                                   "model": model.state_dict(), "optimizer": opt.state_dict(),
                                   "epoch": epoch, "step_in_epoch": step_in_epoch,
                                   "global_step": global_step, "history": history, "acc": acc,
                                   "config": config, "complete": complete, "best": kept,
                                   **extra_state, "rng": torch.get_rng_state()})
        _barrier(dist)

    if start_epoch >= epochs:  # nothing left to do (resumed at the very end)
        checkpoint(epochs, 0, complete=True)
        return history
    for epoch in range(start_epoch, epochs):
        # under DDP each rank's ``data`` holds its own drives (its shard of the frame cache):
        # its batches, cut to the fewest any rank has, since equal counts keep DDP in step
        batches = data.epoch_batches(preset.batch_size, preset.run_length, seed, epoch)
        steps = _min_over_ranks(len(batches), dist)
        batches = batches[:steps]
        first = start_step if epoch == start_epoch else 0
        net.train()
        bar = tqdm(total=steps, initial=first, desc=f"{task} epoch {epoch + 1}/{epochs}",
                   unit="batch", disable=not dist.main, leave=False)
        for i in range(first, steps):
            t0 = time.perf_counter()
            torch.manual_seed(_step_seed(seed, dist.rank, global_step))  # crops and dropout
            b = data.batch(batches[i], preset.crop, train=True)
            b = {k: v.to(dist.device, non_blocking=True) for k, v in b.items()}
            loss, parts = loss_fn(_forward(net, b), b)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            global_step += 1

            n = len(b["steer_past"])
            acc["loss"] += loss.item() * n
            acc["n"] += n
            for k, v in parts.items():
                acc["parts"][k] = acc["parts"].get(k, 0.0) + v * n
            acc["seconds"] += time.perf_counter() - t0
            bar.set_postfix(loss=f"{acc['loss'] / acc['n']:.4f}",
                            samples_s=f"{acc['n'] * dist.world / max(acc['seconds'], 1e-9):.0f}")
            bar.update()
            if progress is not None:
                progress((epoch - start_epoch + (i + 1) / steps) / max(1, epochs - start_epoch))
            if preset.checkpoint_steps and global_step % preset.checkpoint_steps == 0 \
                    and i + 1 < steps:
                checkpoint(epoch, i + 1)
            if on_step is not None:
                on_step(global_step)
        bar.close()
        record = _epoch_record(epoch, acc, global_step, preset.lr, dist)
        if validate:  # every rank computes the same numbers: they stop together
            record.update(validation_loss(model, val, loss_fn, preset.crop, dist.device, dist))
            score = sum(record[k] for k in val_key.split("+"))  # "val_now+val_onset": a sum
            if best is None or score < best["val_loss"]:
                best = {"epoch": epoch + 1, "val_loss": score, "key": val_key,
                        "model": {k: v.detach().clone() for k, v in model.state_dict().items()}}
        history.append(record)
        acc = _new_acc()
        stop = epoch + 1 == epochs or bool(
            best and preset.patience and epoch + 1 - best["epoch"] >= preset.patience)
        if stop and best is not None:
            model.load_state_dict(best["model"])
        checkpoint(epoch + 1, 0, complete=stop)
        if stop:
            break
    return history


def _epoch_record(epoch: int, acc: dict, global_step: int, lr: float, dist: Dist) -> dict:
    """One history.json entry: the epoch's means over all ranks."""
    names = sorted(acc["parts"])
    loss_sum, n_all, *parts = _sum_over_ranks(
        [acc["loss"], acc["n"]] + [acc["parts"][k] for k in names], dist)
    return {"epoch": epoch + 1, "loss": loss_sum / max(n_all, 1),
            **{k: v / max(n_all, 1) for k, v in zip(names, parts)},
            "samples": int(n_all), "seconds": round(acc["seconds"], 3),
            "samples_per_s": n_all / max(acc["seconds"], 1e-9),
            "steps": global_step, "lr": lr}
