"""Walk a scenario programmatically and read its figures and log.

    python examples/walk_a_scenario.py
"""

import ddouble

result = ddouble.walk("semi_fr", duration_s=3.0)
print(f"mean forward speed {result.summary['mean_vx_m_s']:.2f} m/s, fell: {result.summary['fell']}")
table = result.log.to_arrow()  # a pyarrow Table, one row per 50 Hz sample
print(f"{table.num_rows} rows, columns such as {table.column_names[:4]}")
