#!/bin/bash
# in-process A/B of a branch commit against main's package copy: sim and VP half, OC, 3 rounds
set -e
C=$1; S=/work/studies/s19/simbook; F=$S/frozen/$C
if [ ! -d $F ]; then mkdir -p $F; (cd /work/wt/simbook && git archive $C swf_gtsam benchmarks) | tar -x -C $F; fi
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
py=/work/main/.venv/bin/python
cd $F
for data in ${2:-sim victoria-park}; do
  echo "== $data $C $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"
  PYTHONPATH=. $py /work/wt/simbook/benchmarks/results/solvepath/scripts/inproc_ab.py $S/mainpkg $data ${3:-3}
done
echo "== done $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"
