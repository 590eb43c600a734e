#!/usr/bin/env bash
# The zero-shot study at CPU scale: featurized CartPole, the gravity (single_0) and
# pole-length (single_1) settings, all four modes, 5 seeds each, experts (one seed per
# expert context) and random baselines, evaluated on the 84-context grid (50 episodes)
# and scored like the paper (rliable IQM, 95% stratified-bootstrap CIs).
#   bash examples/zsg_cpu.sh [out_dir] [train.py overrides ...]
# Defaults: the model=cpu preset at its default budget. EXPERTS=max (default) trains no
# experts and normalises by CartPole's maximum return, 500, which the paper's experts
# reach in every expert context (docs/method.md 10.5); EXPERTS=trained trains one seed per
# expert context instead (about 50 more minutes on 2 cores). About 1.5 h on 2 cores with
# EXPERTS=max; pass e.g. steps=8000 for a shorter study. SETTINGS (default
# single_0,single_1) and SEEDS (default 0,42,1337,13,71) pick the settings and seeds.
set -euo pipefail
out=${1:-runs/zsg-cpu}
shift || true
common="env=cartpole model=cpu seeds=${SEEDS:-0,42,1337,13,71} progress=false $*"
python train.py $common mode=default setting=default run_dir="$out/default"
for m in hidden concat crssm; do
  python train.py $common mode=$m setting="${SETTINGS:-single_0,single_1}" run_dir="$out/$m"
done
runs="$out/default $out/hidden $out/concat $out/crssm"
if [ "${EXPERTS:-max}" = trained ]; then
  python train.py $common mode=hidden setting=experts seeds=0 run_dir="$out/experts"
  runs="$runs $out/experts"; expert=measured
else
  expert=max
fi
for d in $runs; do
  python eval.py "$d" episodes=50
done
# shellcheck disable=SC2086
python eval.py report $runs expert=$expert out="$out/report"
echo "report: $out/report/table.md"
