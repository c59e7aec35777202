#!/bin/bash
py=/work/main/.venv/bin/python
for i in 1 2; do for c in base_co frozen_final; do
  cd /work/wt/$c; /usr/bin/time -f "$c $i: %e s wall %U s user" env PYTHONPATH=. $py -m swf_gtsam.cli simulate --runs 6 --seed 0 --jobs 2 --quiet --out /tmp/ab_$c_$i 2>&1 | tail -1
done; done
