#!/bin/bash
set -x
PY=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
OUT=/work/studies/s12/lmsched
run() { (cd $1 && PYTHONPATH=$1 /usr/bin/time -v $PY -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 8 --seed 0 --jobs 1 --quiet --out $OUT/$2 "${@:3}") > $OUT/$2.log 2>&1; }
for s in stop_on_predicted_decrease stop_on_model_agreement skip_solve_for_odometry; do
  run /work/wt/lmsched sim8_$s --solver-switch $s
done
