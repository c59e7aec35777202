#!/bin/bash
# inv with --max-update-step 0.5 on the paper's window, 50 runs, both old-landmark rules
cd /work/studies/s18/lead/cap
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
O=/work/studies/s18/lead/cappaper
mkdir -p $O
for rule in with_prior earliest; do
/usr/bin/time -v env PYTHONPATH=$PWD /work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 50 --seed 0 --estimators inv --old-landmark-rule $rule --max-update-step 0.5 --jobs 1 --quiet --out $O/$rule > $O/$rule.log 2>&1
done
