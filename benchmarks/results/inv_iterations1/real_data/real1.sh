#!/bin/bash
# inv (and OC) on UTIAS (cap 10, map) and Victoria Park full, default and --iterations 1
cd /work/studies/s18/frozen_c9e
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 SWF_GTSAM_UTIAS=/work/shared/data/utias_lost_in_the_woods/dataset2.mat
PY="/work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())'"
O=/work/studies/s18/lead
for it in 1 10; do
  /usr/bin/time -v env PYTHONPATH=$PWD /work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' dataset utias --window-landmarks 10 --policies oc,inv --iterations $it --out $O/utias_it$it > $O/utias_it$it.log 2>&1
  /usr/bin/time -v env PYTHONPATH=$PWD /work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' dataset victoria-park --policies oc,inv --iterations $it --out $O/vpfull_it$it > $O/vpfull_it$it.log 2>&1
done
