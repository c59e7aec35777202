#!/bin/bash
# 8-run simulate studies: main (default), branch default, branch with every switch on
set -x
PY=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
OUT=/work/studies/s12/lmsched
run() { (cd $1 && PYTHONPATH=$1 /usr/bin/time -v $PY -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 8 --seed 0 --jobs 1 --quiet --out $OUT/$2 "${@:3}") > $OUT/$2.log 2>&1; }
run /work/main sim8_main
run /work/wt/lmsched sim8_off
run /work/wt/lmsched sim8_all --solver-switch stop_on_predicted_decrease --solver-switch stop_on_model_agreement --solver-switch skip_solve_for_odometry
