#!/bin/bash
out=/work/studies/s19/foldsim/ab
S=/work/studies/s19/foldsim/scripts
P=/work/studies/s19/foldsim/mainpkg
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
tag=$1
cd /work/wt/foldsim
{ date; uptime; PYTHONPATH=. /work/main/.venv/bin/python benchmarks/results/solvepath/scripts/inproc_ab.py $P sim 3; uptime; } > $out/${tag}_sim_update.txt 2>&1
{ date; uptime; PYTHONPATH=. /work/main/.venv/bin/python $S/inproc_ab_switch.py $P victoria-park 3 oc skip_solve_for_odometry; uptime; } > $out/${tag}_vp_skip.txt 2>&1
{ date; uptime; PYTHONPATH=. /work/main/.venv/bin/python $S/inproc_fold_ab.py $P sim 3; uptime; } > $out/${tag}_sim_fold.txt 2>&1
