#!/bin/bash
# Bitwise checks, then the A/B timing (main and branch alternated), from frozen checkouts.
F=/work/studies/s13/fold1/frozen
O=/work/studies/s13/fold1/ab
PY=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
sim() {  # tree tag extra...
  T=$1; TAG=$2; shift 2
  (cd $F/$T && PYTHONPATH=$F/$T $PY -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 3 --seed 0 --jobs 1 --steps 400 --quiet --out $O/sim_$TAG "$@") > $O/sim_$TAG.log 2>&1
}
date > $O/times.txt
sim main main; sim branch branch
sim main main_map --map-size all --estimators batch,std,oc,inv; sim branch branch_map --map-size all --estimators batch,std,oc,inv
(cd $F/branch && $PY benchmarks/compare_results.py $O/sim_main $O/sim_branch) > $O/compare_sim.txt 2>&1
(cd $F/branch && $PY benchmarks/compare_results.py $O/sim_main_map $O/sim_branch_map) > $O/compare_sim_map.txt 2>&1
echo "sims done $(date)" >> $O/times.txt
for r in 1 2; do
  for T in main branch; do
    (cd $F/$T && PYTHONPATH=$F/$T:$F/$T/benchmarks $PY benchmarks/bench_lm_switches.py --data victoria-park --policy oc --repeats 3 --clock cpu --out $O/lm_${T}_$r) > $O/lm_${T}_$r.log 2>&1
    echo "lm $T $r done $(date)" >> $O/times.txt
  done
done
for T in main branch; do
  (cd $F/$T && PYTHONPATH=$F/$T:$F/$T/benchmarks $PY /work/studies/s13/fold1/fold_timers.py oc 3) > $O/parts_${T}.txt 2>&1
done
echo "parts done $(date)" >> $O/times.txt
for T in main branch; do
  (cd $F/$T && PYTHONPATH=$F/$T:$F/$T/benchmarks $PY benchmarks/bench_lockstep.py --data victoria-park --repeats 2 --out $O/lockstep_$T) > $O/lockstep_$T.log 2>&1
  echo "lockstep $T done $(date)" >> $O/times.txt
done
