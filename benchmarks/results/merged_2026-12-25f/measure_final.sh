#!/bin/bash
# end of session: in-process A/B of the session's base (587d599, copied as swf_gtsam_main) against
# the merged code (frozen checkout $F), then the targets' benchmarks on the merged code alone
S=/work/studies/s19/lead; F=${F:-/work/wt/frozen_final}; O=$S/final
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
py=/work/main/.venv/bin/python
stamp() { echo "== $1 $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"; }
cd $F
stamp inproc-sim; PYTHONPATH=. $py benchmarks/results/solvepath/scripts/inproc_ab.py $S/basepkg sim 3 > $O/inproc_sim.txt 2>&1
stamp inproc-vp; PYTHONPATH=. $py benchmarks/results/solvepath/scripts/inproc_ab.py $S/basepkg victoria-park 3 > $O/inproc_vp.txt 2>&1
stamp lockstep-sim; PYTHONPATH=.:benchmarks $py benchmarks/bench_lockstep.py --data sim --repeats 2 > $O/lockstep_sim.md 2>&1
stamp lockstep-sim-b50; PYTHONPATH=.:benchmarks $py benchmarks/bench_lockstep.py --data sim --repeats 2 --block 50 > $O/lockstep_sim_b50.md 2>&1
stamp lockstep-vp; PYTHONPATH=.:benchmarks $py benchmarks/bench_lockstep.py --data victoria-park --repeats 2 > $O/lockstep_vp.md 2>&1
stamp lockstep-vp-b50; PYTHONPATH=.:benchmarks $py benchmarks/bench_lockstep.py --data victoria-park --repeats 2 --block 50 > $O/lockstep_vp_b50.md 2>&1
stamp lm_switches; PYTHONPATH=.:benchmarks $py benchmarks/bench_lm_switches.py --data victoria-park --policy oc --repeats 3 --clock cpu > $O/lm_switches_vp_oc.md 2>&1
stamp sim50; /usr/bin/time -v env PYTHONPATH=. $py -m swf_gtsam.cli simulate --runs 50 --seed 0 --jobs 2 --quiet --out $O/simulate_50runs > $O/sim50.log 2>&1
stamp done
