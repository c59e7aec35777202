#!/bin/bash
cd /work/studies/s14/solvefast/snap
run() { PYTHONPATH=$PWD OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 /work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 10 --seed 0 --jobs 1 "$@"; }
run --out /work/studies/s14/solvefast/sim10_off > /work/studies/s14/solvefast/sim10_off.log 2>&1
run --solver-switch carry_lambda --out /work/studies/s14/solvefast/sim10_carry > /work/studies/s14/solvefast/sim10_carry.log 2>&1
echo done > /work/studies/s14/solvefast/studies.done
