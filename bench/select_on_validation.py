"""Choose the ``cpu`` preset's failure-predictor settings on the validation parts of Datasets 1
and 2, never on Dataset 3: train each variant's failure predictors (camera and signals-only)
beside a trained driving model, score them on the held-out rows, print the figures of
``bench/demo_claims.py`` for each.

    python bench/select_on_validation.py DATA_ROOT [--variants base,no_onset,...]

``DATA_ROOT`` is a `drivefail demo` data root (``demo-dataset/``, ``demo-models/driving.pt``).
Each variant trains into ``DATA_ROOT/select/<variant>/``.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from demo_claims import claims, markdown  # noqa: E402

# preset overrides per variant, every setting that differs between them spelled out (so each
# names the same training whatever the preset's defaults are today)
BEFORE = dict(onset_heads=False, failure_val_key="val_now", failure_epochs=10, signals_epochs=15,
              patience=3, pos_weight=False)  # the cpu preset before this comparison
ONSET = dict(BEFORE, onset_heads=True, failure_val_key="val_now+val_onset")
LONGER = dict(ONSET, failure_epochs=25, signals_epochs=25, patience=5)
CHOSEN = dict(LONGER, failure_epochs=20, signals_epochs=20, pos_weight=True)
VARIANTS = {
    "no_onset": BEFORE,                              # round 1: the onset heads, epochs, balance
    "onset": ONSET,
    "onset_e25": LONGER,
    "onset_e25_pw": dict(LONGER, pos_weight=True),
    "chosen": CHOSEN,                                # round 2: the earlier Dataset-3 choices
    "chosen_plain": dict(CHOSEN, failure_signals="plain"),
    "chosen_small_steps": dict(CHOSEN, failure_batch_size=32, failure_run_length=16,
                               failure_lr=1e-3),  # the driving model's batches and step
    "chosen_finetuned": dict(CHOSEN, frozen_encoder=False),
    # round 3 (issue 16): a driving model whose CNN also learns to predict the human's steering
    # and speed change over the next 2 s (a target from the log, never an input); the failure
    # predictors read that CNN
    "chosen_future8": dict(CHOSEN, future_steps=8),
    # … and its CNN first pretrained that way on a separate generated corpus (--pretrained:
    # docs/pretrain_encoder.py's encoder.pt; no scene labels), the driving model starting there
    "chosen_pretrained_future8": dict(CHOSEN, future_steps=8, pretrained=True),
}
# settings of the driving model: a variant that sets one trains its own beside its predictors
DRIVING = {"pretrained", "future_steps", "future_weight", "epochs", "encoder", "resize", "crop",
           "lr", "batch_size", "run_length", "residual"}


def main(argv=None) -> None:
    from drivefail_core.constants import PAPER_THRESHOLDS
    from drivefail_core.evaluation import validation_table
    from drivefail_core.sources import load_dataset
    from drivefail_core.training import get_preset, train_driving, train_failure

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_root")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--pretrained", help="encoder weights for the variants that ask for them")
    a = ap.parse_args(argv)
    root = Path(a.data_root)
    drives, splits = load_dataset(root / "demo-dataset")
    heads = [{"column": th.column, "t_a": th.t_a_deg, "t_s": th.t_s_kmh, "kind": "paper"}
             for th in PAPER_THRESHOLDS]
    results = {}
    for name in a.variants.split(","):
        if name == "demo":  # the demo's own models as they are (the preset of today)
            val = validation_table(drives, splits, root / "demo-models")
            results[name] = claims(val, heads)
            print("## demo (demo-models/)\n")
            print(markdown(results[name], "validation (Datasets 1 and 2)"), flush=True)
            continue
        overrides = {k: v for k, v in VARIANTS[name].items() if k != "pretrained"}
        pretrained = a.pretrained if VARIANTS[name].get("pretrained") else None
        if VARIANTS[name].get("pretrained") and not pretrained:
            print(f"## {name}: skipped (needs --pretrained, docs/pretrain_encoder.py)\n")
            continue
        out = root / "select" / name
        out.mkdir(parents=True, exist_ok=True)
        own_driving = bool(DRIVING & set(VARIANTS[name]))
        for f in ("driving.pt", "history.json"):
            if not own_driving and not (out / f).exists():
                shutil.copy(root / "demo-models" / f, out / f)
        if not (out / "cache").exists() and (root / "demo-models" / "cache").exists():
            (out / "cache").symlink_to((root / "demo-models" / "cache").resolve())
        preset = get_preset(a.preset, **overrides)
        t0 = time.perf_counter()
        if own_driving:
            train_driving(drives, splits, out, preset=preset, resume=True, pretrained=pretrained)
        for camera in (True, False):
            train_failure(drives, splits, out, preset=preset, camera=camera, resume=True)
        val = validation_table(drives, splits, out)
        c = claims(val, heads)
        c["train_s"] = time.perf_counter() - t0
        results[name] = c
        print(f"## {name} {VARIANTS[name]} {pretrained or ''} ({c['train_s']:.0f} s)\n")
        print(markdown(c, "validation (Datasets 1 and 2)"), flush=True)
    old = root / "select" / "results.json"
    merged = {**(json.loads(old.read_text()) if old.exists() else {}), **results}
    old.write_text(json.dumps(merged, indent=1))


if __name__ == "__main__":
    main()
