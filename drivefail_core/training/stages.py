"""The paper's two trainings (§IV-A): the driving model on Dataset 1; then its errors on
Dataset 2 give the failure labels, and the failure predictor (same RCNet, trunk initialised from
the driving model) trains on Dataset 2. Beside them, for the evidence: the signals-only failure
predictor (``camera=False``, the camera ablation) and more driving models with other seeds (a
deep ensemble).

Each writes ``<out>/<name>.pt`` and its part of ``<out>/history.json``; every frame is decoded
once into ``<out>/cache/`` (``frames.load_frames``). The last part of every drive validates
(``data.validation_split``): Dataset 3 decides nothing.

Under ``torchrun`` each rank holds only its own block of the drives (``sharding.Shards.block``,
as evaluation splits them): it decodes and keeps their frames (its shard of the frame cache),
trains on their windows and validates on theirs, the losses summed over ranks. What is small and
must be the same everywhere — the signal normalisation, the driving model's predictions on
Dataset 2 (gathered), the labels and their class weights — covers every drive on every rank.
"""
from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..constants import FIRST_T, HORIZON, K
from ..drive import Drive
from ..errors import BadDataError
from ..frames import load_frames
from ..metrics import mae
from ..sharding import Shards
from ..models import RCNet, RCNetConfig, load_torchvision_weights
from .config import Preset, get_preset
from .data import VAL_GAP, Norm, Windows, crop_frames, failure_labels, split_drives, validation_split
from .inference import driving_predictions, model_from_checkpoint
from .loop import (Dist, driving_loss, failure_loss, fit, load_checkpoint, positive_weights,
                   set_deterministic, setup_distributed, update_history)

FAILURE_NAMES = {True: "failure", False: "failure-signals"}  # camera → checkpoint name


def _start(preset: str | Preset, out) -> tuple[Preset, Path, Dist]:
    """The preset, the output folder and this process's place in a DDP run; torch made
    deterministic (with the preset's thread count)."""
    preset = get_preset(preset)
    dist = setup_distributed()
    set_deterministic(preset.threads)
    return preset, Path(out), dist


def _config(preset: Preset, seed: int, epochs: int, pretrained) -> dict:
    """The training settings a checkpoint and history.json record."""
    return {**asdict(preset), "seed": seed, "epochs_run": epochs,
            "pretrained": str(pretrained) if pretrained else None, "k": K, "horizon": HORIZON}


def _validation(drives: list[Drive], preset: Preset) -> tuple[list, list, dict]:
    """Training and validation spans of ``drives`` and what the checkpoint says about them."""
    # a longer label horizon (or future head) needs a longer gap
    gap = max(VAL_GAP, preset.failure_horizon + K, preset.future_steps + K)
    train, val = validation_split([len(d) for d in drives], preset.val_fraction, gap)
    if not sum(b - a for a, b in train):
        raise BadDataError(f"drives {[d.drive_id for d in drives]}: too short to hold out "
                           f"{preset.val_fraction:.0%} for validation with a {gap}-frame gap")
    info = {"fraction": preset.val_fraction, "gap": gap,
            "rows": {d.drive_id: [int(a), int(b)] for d, (a, b) in zip(drives, val)}}
    return train, val, info


def ensemble_names(members: int) -> list[str]:
    """Checkpoint names of an ensemble of driving models: ``driving`` (the one the failure
    labels come from), then ``driving-e1``, ``driving-e2``, …"""
    return ["driving"] + [f"driving-e{k}" for k in range(1, members)]


def ensemble_members(folder) -> list[Path]:
    """The ensemble members beside ``driving.pt`` in ``folder`` (``driving-e1.pt``, … up to the
    first one missing)."""
    out, k = [], 1
    while (Path(folder) / f"driving-e{k}.pt").is_file():
        out.append(Path(folder) / f"driving-e{k}.pt")
        k += 1
    return out


def train_driving(drives: dict[str, Drive], splits: dict, out, *, preset: str | Preset = "cpu",
                  epochs: int | None = None, seed: int = 0, pretrained=None, resume: bool = False,
                  member: int = 0, on_step=None, progress=None) -> Path:
    """Train the driving model on Dataset 1; writes ``<out>/driving.pt`` and history.json.
    ``member`` k ≥ 1: ensemble member ``driving-e<k>.pt``, seed ``seed + k``."""
    preset, out, dist = _start(preset, out)
    epochs = epochs or preset.epochs
    name, seed = ensemble_names(member + 1)[member], seed + member
    train = split_drives(drives, splits, "1")
    mine = _shard(train, dist)  # this rank's drives (all of them in one process)
    frames = load_frames(train[mine], preset.resize, out / "cache", desc="frames (Dataset 1)")
    norm = Norm.fit(train)
    spans, val_spans, val_info = _validation(train, preset)
    data = Windows(train[mine], frames, norm, spans=spans[mine], future=preset.future_steps)
    val_spans = val_spans[mine]

    torch.manual_seed(seed)
    model = RCNet(RCNetConfig(encoder=preset.encoder, task="driving", dropout=preset.dropout,
                              residual=preset.residual, future_steps=preset.future_steps))
    if pretrained:
        load_torchvision_weights(model.encoder, pretrained)

    ckpt = out / f"{name}.pt"
    config = _config(preset, seed, epochs, pretrained)
    history = fit(model, data, task="driving", preset=preset, epochs=epochs, seed=seed, ckpt=ckpt,
                  config=config, resume=resume, on_step=on_step, progress=progress, dist=dist,
                  val=data.part(val_spans),
                  # with a future head, the epoch is the one that drives best
                  val_key="val_speed+val_steer" if preset.future_steps else "val_loss",
                  loss=(lambda o, b: driving_loss(o, b, future_weight=preset.future_weight))
                  if preset.future_steps else None,
                  extra_state={"norm": asdict(norm), "train_drives": [d.drive_id for d in train],
                               "validation": val_info})
    if dist.main:
        update_history(out, name, history, {"config": config, **_best(ckpt)})
    return ckpt


def _shard(drives: list[Drive], dist: Dist) -> slice:
    """This rank's contiguous block of ``drives``, of about equal frames (all in one process).
    Every rank needs a drive: a rank without one would hold every other back (DDP steps
    together, as many as the rank with the fewest batches)."""
    blocks = [Shards(r, dist.world).block([len(d) for d in drives]) for r in range(dist.world)]
    empty = [r for r, b in enumerate(blocks) if b.stop <= b.start]
    if drives and empty:
        raise BadDataError(f"{dist.world} ranks need at least {dist.world} drives of about equal "
                           f"length to train on (each rank trains on its own drives); got "
                           f"{len(drives)}, none for rank(s) {', '.join(map(str, empty))}")
    return blocks[dist.rank]


def _best(ckpt: Path) -> dict:
    best = load_checkpoint(ckpt).get("best") or {}
    return {"best_epoch": best.get("epoch"), "best_val_loss": best.get("val_loss")}


def train_failure(drives: dict[str, Drive], splits: dict, out, *, preset: str | Preset = "cpu",
                  epochs: int | None = None, seed: int = 0, resume: bool = False,
                  camera: bool = True, on_step=None, progress=None,
                  predictions: dict[str, dict] | None = None, pretrained=None) -> Path:
    """Label Dataset 2 with the driving model's failures, train the failure predictor on it
    (trunk from the driving model); writes ``<out>/failure.pt``. ``camera=False``: the
    signals-only predictor (no CNN, visual FC or visual LSTM), ``<out>/failure-signals.pt``.

    ``predictions``: another driving model's, per drive of Dataset 2 (``predictions.py``), in
    place of ``<out>/driving.pt``: the signals are normalised on Dataset 1 and the network starts
    from scratch (its CNN from ``pretrained`` ImageNet weights when given; trained, never
    frozen, without them)."""
    preset, out, dist = _start(preset, out)
    epochs = epochs or (preset.failure_epochs if camera else
                        preset.signals_epochs or preset.failure_epochs)
    name = FAILURE_NAMES[camera]
    driving = load_checkpoint(out / "driving.pt", complete=True) if predictions is None else None
    set2 = split_drives(drives, splits, "2")
    mine = _shard(set2, dist)  # this rank's drives: their frames only (all in one process)
    frames = load_frames(set2[mine], preset.resize, out / "cache", desc="frames (Dataset 2)") \
        if camera or predictions is None else [None] * len(set2[mine])
    if driving is not None:
        driving_model = model_from_checkpoint(driving)
        dcfg, norm_state = driving["config"], driving["norm"]
        # the labels: where the driving model fails on Dataset 2, over the next HORIZON frames;
        # each rank predicts its drives, every rank gets all (two numbers per frame)
        preds = [p for part in Shards(dist.rank, dist.world).all_gather(driving_predictions(
            driving, set2[mine], frames, device=dist.device, desc="driving model on Dataset 2"))
            for p in part]
        base, trunk = driving_model.config, driving_model.trunk_state_dict()
    else:
        norm_state = asdict(Norm.fit(split_drives(drives, splits, "1")))
        preds = [predictions[d.drive_id] for d in set2]
        dcfg = {"encoder": preset.encoder, "resize": preset.resize, "crop": preset.crop,
                "pretrained": str(pretrained) if pretrained else None}
        base, trunk = RCNetConfig(encoder=preset.encoder), {}
        if not pretrained:  # a random CNN's features are no input to freeze
            preset = replace(preset, frozen_encoder=False)
    norm = Norm(**norm_state)
    torch.manual_seed(seed + 1)
    # the same network with failure heads; its trunk starts from the driving model's
    model = RCNet(replace(base, task="failure", dropout=preset.dropout, future_steps=0,
                          residual=False, camera=camera, signal_features=preset.failure_signals,
                          now_heads=preset.now_heads, onset_heads=preset.onset_heads,
                          signal_norm=(norm.steer_mean, norm.steer_std, norm.speed_mean,
                                       norm.speed_std)))
    own = model.state_dict()
    model.load_state_dict({k: v for k, v in trunk.items()
                           if k in own and own[k].shape == v.shape}, strict=False)
    if predictions is not None and pretrained and camera:
        load_torchvision_weights(model.encoder, pretrained)
    mc = model.config
    labels = [failure_labels(d, p["steer_pred_deg"], p["speed_pred_kmh"], mc.paper_thresholds,
                             mc.grid_t_a, mc.grid_t_s, m=preset.failure_horizon)
              for d, p in zip(set2, preds)]
    spans, val_spans, val_info = _validation(set2, preset)
    features = None
    if camera and preset.frozen_encoder:
        for p in model.encoder.parameters():
            p.requires_grad_(False)
        features = encoder_features(model, frames, dcfg["crop"], preset.feature_crops, seed,
                                    dist.device)
    data = Windows(set2[mine], frames if camera and features is None else None, norm,
                   labels[mine], spans=spans[mine], features=features)

    loss = None
    if preset.pos_weight:
        train_labels = {k: torch.from_numpy(np.concatenate(
            [lab[k][a:b] for lab, (a, b) in zip(labels, spans)])) for k in labels[0]}
        weights = {k: v.to(dist.device) for k, v in positive_weights(train_labels).items()}

        def loss(out_, batch):
            return failure_loss(out_, batch, weights)

    ckpt = out / f"{name}.pt"
    label_info = _label_info(set2, preds, labels, mc.paper_thresholds)
    config = {**_config(preset, seed, epochs, dcfg.get("pretrained")),
              "encoder": dcfg["encoder"], "resize": dcfg["resize"], "crop": dcfg["crop"],
              "camera": camera, "driving_model": "own" if predictions is None else "imported"}
    steps = replace(preset, crop=config["crop"], lr=preset.failure_lr or preset.lr,
                    batch_size=preset.failure_batch_size or preset.batch_size,
                    run_length=preset.failure_run_length or preset.run_length)
    history = fit(model, data, task="failure", preset=steps,
                  epochs=epochs, seed=seed + 1, ckpt=ckpt, config=config, resume=resume,
                  on_step=on_step, progress=progress, dist=dist, val=data.part(val_spans[mine]),
                  val_key=preset.failure_val_key if mc.now_heads else "val_loss", loss=loss,
                  extra_state={"norm": norm_state, "labels": label_info,
                               "validation": val_info,
                               # also in model_config; kept for readers of the older layout
                               "paper_thresholds": [list(t) for t in mc.paper_thresholds],
                               "grid_t_a": list(mc.grid_t_a), "grid_t_s": list(mc.grid_t_s),
                               "train_drives": [d.drive_id for d in set2]})
    if dist.main:
        update_history(out, name, history, {"config": config, **label_info, **_best(ckpt)})
    return ckpt


@torch.no_grad()
def encoder_features(model: RCNet, frames: list[np.ndarray], crop: int, n_crops: int, seed: int,
                     device="cpu", chunk: int = 512) -> list[np.ndarray]:
    """A frozen encoder's outputs per drive, (1 + n_crops, n, D) float32: the centred crop, then
    ``n_crops`` random crops of every frame (a pure function of ``seed``)."""
    was_training = model.training
    model.eval().to(device)
    gen = torch.Generator().manual_seed(seed)
    out = []
    for fr in tqdm(frames, desc="encoder features", unit="drive", leave=False):
        views = []
        for c in range(1 + n_crops):
            feats = []
            for a in range(0, len(fr), chunk):
                x = torch.from_numpy(np.array(fr[a:a + chunk]))
                x = crop_frames(x, crop, train=c > 0, generator=gen)
                feats.append(model.encode(x.to(device)).float().cpu())
            views.append(torch.cat(feats))
        out.append(torch.stack(views).numpy())
    model.train(was_training)
    return out


def _label_info(set2: list[Drive], preds: list[dict], labels: list[dict], thresholds) -> dict:
    """The driving model's MAE on Dataset 2 and the rate of each paper threshold's labels."""
    a = np.concatenate([d.signals["steer_deg"].to_numpy()[FIRST_T:] for d in set2])
    s = np.concatenate([d.signals["speed_kmh"].to_numpy()[FIRST_T:] for d in set2])
    ap = np.concatenate([p["steer_pred_deg"] for p in preds])
    sp = np.concatenate([p["speed_pred_kmh"] for p in preds])
    pos = np.concatenate([lab["paper"][FIRST_T:] for lab in labels]).mean(axis=0)
    return {"dataset2_mae": {"steer_deg": mae(a, ap), "speed_kmh": mae(s, sp)},
            "dataset2_hazard_rate": {f"{ta:g}/{ts:g}": float(r) for (ta, ts), r in
                                     zip(thresholds, pos)}}
