#!/usr/bin/env bash
# Run every benchmark once, writing runs/bench/<name>/summary.json.
set -euo pipefail
cd "$(dirname "$0")/.."
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
.venv/bin/ddouble bench controller --out runs/bench/controller
.venv/bin/ddouble bench controller --load 1 --out runs/bench/controller_shared
.venv/bin/ddouble bench controller --paced --load 1 --out runs/bench/controller_shared_paced
# SCHED_FIFO needs root, CAP_SYS_NICE or RLIMIT_RTPRIO: where it is refused (exit 2, one
# line) the other benchmarks still run; any other failure stops the script.
.venv/bin/ddouble bench controller --paced --load 1 --rt-priority 50 --out runs/bench/controller_shared_rt \
  || [ $? -eq 2 ]
.venv/bin/ddouble bench qp --out runs/bench/qp
.venv/bin/ddouble bench perception --out runs/bench/perception
.venv/bin/ddouble bench sync --out runs/bench/sync
.venv/bin/ddouble bench a1-link --out runs/bench/a1-link
