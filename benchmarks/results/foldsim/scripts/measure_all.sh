#!/bin/bash
# in-process A/B of the branch against main's package copy (mainpkg/swf_gtsam_main), BLAS on one thread
out=/work/studies/s19/foldsim/ab
mkdir -p $out
S=/work/studies/s19/foldsim/scripts
P=/work/studies/s19/foldsim/mainpkg
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
cd /work/wt/foldsim
tag=$1
{ date; uptime; PYTHONPATH=. /work/main/.venv/bin/python $S/inproc_fold_ab.py $P sim 3; uptime; } > $out/${tag}_sim_fold.txt 2>&1
{ date; uptime; PYTHONPATH=. /work/main/.venv/bin/python $S/inproc_fold_ab.py $P victoria-park 3; uptime; } > $out/${tag}_vp_fold.txt 2>&1
{ date; uptime; PYTHONPATH=. /work/main/.venv/bin/python $S/inproc_ab_switch.py $P victoria-park 3 oc skip_solve_for_odometry; uptime; } > $out/${tag}_vp_skip.txt 2>&1
{ date; uptime; PYTHONPATH=. /work/main/.venv/bin/python benchmarks/results/solvepath/scripts/inproc_ab.py $P sim 3; uptime; } > $out/${tag}_sim_update.txt 2>&1
cd /work/main
{ date; uptime; PYTHONPATH=/work/main /work/main/.venv/bin/python $S/inproc_fold_ab.py $P sim 3; uptime; } > $out/null_sim_fold.txt 2>&1
