#!/bin/bash
# inv (and OC) with --max-update-step 0.5 on Victoria Park (half, full) and UTIAS (cap 10), map kept
cd /work/studies/s18/lead/cap
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 SWF_GTSAM_UTIAS=/work/shared/data/utias_lost_in_the_woods/dataset2.mat
O=/work/studies/s18/lead/capreal
mkdir -p $O
run() { name=$1; shift; /usr/bin/time -v env PYTHONPATH=$PWD /work/main/.venv/bin/python -c 'import sys; from swf_gtsam.cli import main; sys.exit(main())' "$@" --out $O/$name > $O/$name.log 2>&1; }
run utias_cap05 dataset utias --window-landmarks 10 --policies oc,inv --max-update-step 0.5 --quiet
run vphalf_cap05 dataset victoria-park --half --policies oc,inv --max-update-step 0.5 --quiet
run vphalf_default dataset victoria-park --half --policies oc,inv --quiet
run vpfull_cap05 dataset victoria-park --policies oc,inv --max-update-step 0.5 --quiet
