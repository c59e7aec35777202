#!/bin/bash
# simulate on main and on the branch; compare_results.py A B
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
O=/work/studies/s13/stepcost/sim; P=/work/main/.venv/bin/python
mkdir -p $O
for side in main stepcost; do
  dir=/work/main; [ $side = stepcost ] && dir=/work/wt/stepcost
  cd $dir
  PYTHONPATH=$dir $P -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 3 --seed 0 --jobs 1 --steps 400 --quiet --out $O/default_$side > $O/default_$side.log 2>&1
  PYTHONPATH=$dir $P -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' simulate --runs 3 --seed 0 --jobs 1 --steps 400 --map-size all --estimators batch,std,oc,inv --quiet --out $O/map_$side > $O/map_$side.log 2>&1
done
cd /work/wt/stepcost
PYTHONPATH=. $P benchmarks/compare_results.py $O/default_main/results.json $O/default_stepcost/results.json > $O/compare_default.txt 2>&1
PYTHONPATH=. $P benchmarks/compare_results.py $O/map_main/results.json $O/map_stepcost/results.json > $O/compare_map.txt 2>&1
echo done > $O/done
