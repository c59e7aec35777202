#!/bin/bash
# final measurements of a frozen commit: micro A/B (sim, VP), in-process A/B (sim, VP, 5 rounds), phase profiles
C=$1; S=/work/studies/s19/simbook
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
py=/work/main/.venv/bin/python
stamp() { echo "== $1 $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"; }
$S/scripts/ab.sh $C sim 5 > $S/ab/${C}_sim_r5.txt 2>&1
$S/scripts/ab.sh $C victoria-park 5 > $S/ab/${C}_vp_r5.txt 2>&1
cd $S/frozen/$C
stamp bench-sim; PYTHONPATH=.:/work/wt/simbook/tests:benchmarks $py benchmarks/bench_bookkeeping.py --data sim --steps 400 --rounds 7 > $S/bench_bookkeeping_sim_$C.md 2>&1
stamp bench-vp; PYTHONPATH=.:/work/wt/simbook/tests:benchmarks $py benchmarks/bench_bookkeeping.py --data victoria-park --steps 1000 --rounds 7 > $S/bench_bookkeeping_vp_$C.md 2>&1
stamp prof; $S/scripts/prof_pair.sh $C 1 sim > $S/prof/pair_final_sim.log 2>&1
stamp done
