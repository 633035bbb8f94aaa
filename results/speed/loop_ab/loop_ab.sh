#!/bin/bash
# issue 36's loop figures: the ladder's push learners, ca376f8 (before) against this tree (after), alone, in turn
out=/work/main/runs/loop_ab; mkdir -p $out
run() { # tree tag learner steps
  cd $1; rm -rf reports/ladder
  local t0=$(date +%s.%N)
  PYTHONPATH=$1 VGPA_JAX_CACHE=/tmp/jaxcache /work/main/.venv/bin/python benchmarks/ladder.py --learners $3 --rungs stand --steps $4 --trials 1 --val-scenes 12 --db sqlite:///$out/$2-$3-$4.db > $out/$2-$3-$4.log 2>&1
  local t1=$(date +%s.%N)
  cp reports/ladder/$3-stand-s0-$4.json $out/$2-$3-$4-$5.json 2>/dev/null
  echo "$2 $3 $4 round$5 wall $(echo "$t1 - $t0" | bc) load $(cut -d' ' -f1 /proc/loadavg)" >> $out/summary.txt
}
for r in 1 2; do run /work/before before ddpg 3000 $r; run /work/after after ddpg 3000 $r; done
run /work/after after ddpg 20000 1; run /work/before before ddpg 20000 1
run /work/before before tqc 20000 1; run /work/after after tqc 20000 1
echo done >> $out/summary.txt
