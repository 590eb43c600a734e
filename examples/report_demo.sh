#!/usr/bin/env bash
# A report you can look at without a GPU: debug-sized CartPole agents trained on the CPU
# (all four methods x three settings, two seeds; experts; random baselines), evaluated on
# the 84-context grid and scored like the paper. About 10-15 minutes on 2 cores.
# The numbers mean nothing (tiny models, 1.2k env steps); the layout is the real one.
#   bash examples/report_demo.sh [out_dir]      ->  <out_dir>/report/table.md and PNGs
set -euo pipefail
out=${1:-runs/demo}
common="env=cartpole model=debug seeds=0,42 steps=1200 progress=false"
python train.py $common mode=default run_dir="$out/default"
for m in hidden concat crssm; do
  python train.py $common mode=$m setting=single_0,single_1,dual run_dir="$out/$m"
done
python train.py env=cartpole model=debug mode=hidden setting=experts seeds=0 steps=600 \
  progress=false run_dir="$out/experts"
for d in default hidden concat crssm experts; do
  python eval.py "$out/$d" episodes=10
done
python eval.py report "$out"/default "$out"/hidden "$out"/concat "$out"/crssm "$out"/experts \
  out="$out/report" reps=500
echo "report: $out/report/table.md"
