"""Read a recorded log back (a run's log.parquet, or the one run_the_double.py writes).

    python examples/replay_a_log.py [PATH]
"""

import sys

import numpy as np

import ddouble

path = sys.argv[1] if len(sys.argv) > 1 else "/tmp/ddouble_example_run.parquet"
table = ddouble.read_log(path)
t = np.asarray(table.column("time_s"))
print(f"{path}: {table.num_rows} rows over {t[-1] - t[0]:.2f} s")
print("replay it as the real side of a new run:")
print(f"  ddouble run --scenario semi_fr --real replay:{path}")
