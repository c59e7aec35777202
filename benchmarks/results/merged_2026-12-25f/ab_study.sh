#!/bin/bash
# the study's CPU, the session's base (587d599) and the merged code alternated; round 0 warms numba's cache
py=/work/main/.venv/bin/python
for i in 0 1 2 3; do for c in base_co frozen_final; do
  cd /work/wt/$c; /usr/bin/time -f "$c $i: %e s wall %U s user" env PYTHONPATH=. $py -m swf_gtsam.cli simulate --runs 8 --seed 0 --jobs 2 --quiet --out /tmp/ab_${c}_$i 2>&1 | tail -1
done; done
