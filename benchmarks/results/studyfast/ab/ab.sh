#!/bin/bash
# Whole-study A/B: simulate --runs 4 from the frozen checkout (a8e5fe1), options off / window_last+batch /
# window_final+batch, alternated, 4 rounds; /usr/bin/time user CPU per process.
cd /work/studies/s18/studyfast/ab/src
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
O=/work/studies/s18/studyfast/ab
PY=/work/main/.venv/bin/python
sim() { env PYTHONPATH=$PWD $PY -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --seed 0 --jobs 1 --quiet "$@"; }
# warm the numba cache of this checkout (not timed)
sim --runs 1 --steps 50 --out $O/warm > /dev/null 2>&1
declare -A OPTS=( [off]="" [last]="--covariance-from-solve window_last --covariance-from-solve batch" [final]="--covariance-from-solve window_final --covariance-from-solve batch" )
for r in 1 2 3 4; do
  if (( r % 2 )); then order="off last final"; else order="final last off"; fi
  for arm in $order; do
    rm -rf $O/${arm}_r$r
    echo "round $r $arm start $(date -u +%T) load $(cut -d' ' -f1 /proc/loadavg)" >> $O/log.txt
    /usr/bin/time -f "round $r $arm user %U s sys %S s wall %e s" -a -o $O/time.txt bash -c "$(declare -f sim); PY=$PY; sim --runs 4 ${OPTS[$arm]} --out $O/${arm}_r$r" > $O/${arm}_r$r.log 2>&1
  done
done
echo done >> $O/log.txt
