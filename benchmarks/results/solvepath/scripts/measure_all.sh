#!/bin/bash
# in-process A/B (main copy vs frozen branch), then bench_lockstep and bench_lm_switches alternated
S=/work/studies/s15/solvepath; B=$S/frozen_c3
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
py=/work/main/.venv/bin/python
stamp() { echo "== $1 $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"; }
cd $B
stamp inproc-vp; PYTHONPATH=. $py $S/scripts/inproc_ab.py $S/mainpkg victoria-park 3
stamp inproc-sim; PYTHONPATH=. $py $S/scripts/inproc_ab.py $S/mainpkg sim 3
for round in 1 2; do
  for which in main branch; do
    if [ $which = main ]; then d=/work/main; else d=$B; fi
    stamp "lockstep-vp $which $round"
    (cd $d && PYTHONPATH=.:benchmarks $py benchmarks/bench_lockstep.py --data victoria-park --repeats 2 > $S/lockstep_vp_${which}_$round.md 2>&1)
  done
done
for which in main branch; do
  if [ $which = main ]; then d=/work/main; else d=$B; fi
  stamp "lockstep-sim $which"
  (cd $d && PYTHONPATH=.:benchmarks $py benchmarks/bench_lockstep.py --data sim --repeats 2 > $S/lockstep_sim_${which}.md 2>&1)
done
for which in main branch; do
  if [ $which = main ]; then d=/work/main; else d=$B; fi
  stamp "lm_switches $which"
  (cd $d && PYTHONPATH=.:benchmarks $py benchmarks/bench_lm_switches.py --data victoria-park --policy oc --repeats 3 --clock cpu > $S/lm_switches_${which}.md 2>&1)
done
stamp done
