"""A stand-in for another team's driving model, for the "bring your own driving model" example:
the human's steering and speed 0.25 s late and low-passed over 0.5 s, logged at 10 Hz, one
prediction table per recording (docs/formats.md, "Prediction tables").

    python docs/lagged_model.py DATASET OUT [--lag-s 0.25] [--smooth-s 0.5]
"""
import argparse

from drivefail_core.testing import write_lagged_predictions

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("dataset")
p.add_argument("out")
p.add_argument("--lag-s", type=float, default=0.25)
p.add_argument("--smooth-s", type=float, default=0.5)
a = p.parse_args()
print(f"wrote {write_lagged_predictions(a.dataset, a.out, lag_s=a.lag_s, smooth_s=a.smooth_s)}")
