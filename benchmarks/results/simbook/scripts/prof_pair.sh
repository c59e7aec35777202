#!/bin/bash
# phase profile (benchmarks/profile_update.py) of main and of a frozen branch commit, alternated
C=$1; R=${2:-1}; DATA=${3:-sim}; S=/work/studies/s19/simbook
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
py=/work/main/.venv/bin/python
for r in $(seq 1 $R); do
  for which in main branch; do
    if [ $which = main ]; then d=/work/main; else d=$S/frozen/$C; fi
    echo "== $which $r $DATA $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"
    (cd $d && PYTHONPATH=.:benchmarks $py benchmarks/profile_update.py --data $DATA --policy oc --steps 400 --out $S/prof/${DATA}_${which}_$r > /dev/null 2>&1)
  done
done
echo "== done $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"
