#!/bin/bash
# Sequential measurements of branch odoskip against its base 9798109 (BLAS on one thread).
set -u
O=/work/studies/s17/odoskip
B=/work/wt/odoskip
P=/work/main/.venv/bin/python
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
cd $B
rev=$(git rev-parse --short HEAD)
echo "$(date -u +%T) start $rev load $(cut -d' ' -f1 /proc/loadavg)"
PYTHONPATH=. $P benchmarks/fingerprint_records.py 250 0 batch,std,pl,oc,inv > $O/fp/branch_${rev}_0.txt 2>&1
PYTHONPATH=. $P benchmarks/fingerprint_records.py 250 all batch,std,pl,oc,inv > $O/fp/branch_${rev}_all.txt 2>&1
echo "$(date -u +%T) fingerprints done"
mkdir -p $O/digest
PYTHONPATH=$O/mainpkg:. $P benchmarks/results/odostep/scripts/digest_switch.py swf_gtsam_main victoria-park oc,std,pl,inv skip_solve_for_odometry > $O/digest/vp_main.txt 2>&1
PYTHONPATH=. $P benchmarks/results/odostep/scripts/digest_switch.py swf_gtsam victoria-park oc,std,pl,inv skip_solve_for_odometry > $O/digest/vp_branch_${rev}.txt 2>&1
PYTHONPATH=$O/mainpkg:. $P benchmarks/results/odostep/scripts/digest_switch.py swf_gtsam_main sim oc,std,pl,inv skip_solve_for_odometry > $O/digest/sim_main.txt 2>&1
PYTHONPATH=. $P benchmarks/results/odostep/scripts/digest_switch.py swf_gtsam sim oc,std,pl,inv skip_solve_for_odometry > $O/digest/sim_branch_${rev}.txt 2>&1
echo "$(date -u +%T) digests done"
for sw in skip_solve_for_odometry none; do
  echo "$(date -u +%T) ab $sw load $(cut -d' ' -f1 /proc/loadavg)" >> $O/ab/log.txt
  PYTHONPATH=. $P benchmarks/results/odostep/scripts/inproc_ab_switch.py $O/mainpkg victoria-park 3 oc $sw > $O/ab/final_${rev}_${sw}.txt 2>&1
done
echo "$(date -u +%T) ab done"
mkdir -p $O/lm
for r in 1 2; do
  for side in base branch; do
    d=$([ $side = base ] && echo $O/base || echo $B)
    echo "$(date -u +%T) lm $side $r load $(cut -d' ' -f1 /proc/loadavg)" >> $O/lm/log.txt
    (cd $d && PYTHONPATH=.:benchmarks $P benchmarks/bench_lm_switches.py --data victoria-park --policy oc --repeats 3 --clock cpu > $O/lm/${side}_r${r}.md 2>&1)
  done
done
echo "$(date -u +%T) all done"
