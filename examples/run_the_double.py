"""Run the real side and its double on a soft tile, in lockstep, and look at the discrepancy.

    python examples/run_the_double.py
"""

import numpy as np

import ddouble

result = ddouble.run("semi_fr", real="sim", duration_s=4.0)
table = result.log.to_arrow()
# disc_* are the real robot's minus the double's state; c_gt_* the true collapsibility.
knee = np.asarray(table.column("disc_q_FR_lower_rad"))
c_gt = np.asarray(table.column("real_c_gt_FR"))
print(f"{table.num_rows} pairs; FR knee discrepancy up to {np.abs(knee).max():.3f} rad")
print(f"FR foot's true collapsibility up to {c_gt.max():.2f}")
result.log.write("/tmp/ddouble_example_run.parquet")
