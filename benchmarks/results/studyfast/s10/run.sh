#!/bin/bash
# 10-run studies: option off, window_final+batch, window_last+batch (worktree code)
cd /work/studies/s18/studyfast/s10/src
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
O=/work/studies/s18/studyfast/s10
run() { name=$1; shift; rm -rf $O/$name; /usr/bin/time -f "$name user %U s wall %e s" -a -o $O/time.txt env PYTHONPATH=$PWD /work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 10 --seed 0 --jobs 1 --quiet "$@" --out $O/$name > $O/$name.log 2>&1; }
run off
run final_batch --covariance-from-solve window_final --covariance-from-solve batch
run last_batch --covariance-from-solve window_last --covariance-from-solve batch
