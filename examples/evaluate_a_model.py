"""Estimate each foot's collapsibility with the shipped model on a fresh lockstep run.

    python examples/evaluate_a_model.py
"""

from pathlib import Path

import numpy as np

import ddouble
from ddouble.perception.windows import trial_from_table

model = ddouble.load_model(Path(__file__).resolve().parents[1] / "models" / "default.safetensors")
run = ddouble.run("semi_fr", duration_s=4.0, seed=7)
trial = trial_from_table(run.log.to_arrow(), {"trial_id": "example"})
c_hat = model.estimate_trial(trial)  # (T, 4) in FL, FR, BL, BR order; NaN before 0.5 s
start = model.spec.first_index
mae = 100 * np.nanmean(np.abs(c_hat[start:] - trial.c_gt[start:]), axis=0)
print("MAE % per foot (FL, FR, BL, BR):", np.round(mae, 2))
