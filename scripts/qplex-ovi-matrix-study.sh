#!/usr/bin/env bash
# Why did QPLEX-OVI reach 8 in only some seeds of the matrix game? One axis at a time,
# 5 seeds per point, everything else at the matrix-ovi/qplex-ovi preset as it was until
# 2026-12-24, when it annealed epsilon from 1 to 0.05 over the first 2500 steps (the
# preset now explores uniformly; the study's base sets the old schedule explicitly):
#   schedule: epsilon anneal length and total steps, and uniform exploration throughout
#             (epsilon fixed at 1: the uniform-data protocol of the QTRAN/QPLEX papers'
#             matrix games);
#   kl_coef:  the weight of the local KL constraint (Eq. 12);
#   beta:     the weight of negative errors in the optimistic loss (Eq. 4), under the
#             preset schedule and under uniform exploration;
#   temperature: T of the instructors' policy softmax(Q_I / T) in the local constraint.
# Usage: scripts/qplex-ovi-matrix-study.sh OUT [OVI_BINARY]
# Then: ovi aggregate OUT/<axis> for each axis directory.
set -euo pipefail
out=${1:?usage: $0 OUT [OVI_BINARY]}
ovi=${2:-target/release/ovi}
# Config keys (kept here so a rename is one line).
KL=${KL_KEY:-learner.ovi.kl_coef}
BETA=${BETA_KEY:-learner.ovi.beta}
TEMP=${TEMP_KEY:-learner.ovi.instructor_temperature}
sweep() { "$ovi" sweep --preset matrix-ovi/qplex-ovi --seeds 5 --run local --jobs 1 --quiet "$@"; }
# The study's base: the annealed schedule (the current preset is the uniform row).
annealed() { sweep --set learner.epsilon_finish=0.05 "$@"; }

# Schedules: (anneal, t_max). The study's base is (2500, 5000).
for pair in 2500:5000 10000:20000 25000:50000; do
    anneal=${pair%%:*}; tmax=${pair##*:}
    annealed --out "$out/schedule-anneal${anneal}-t${tmax}" \
        --set learner.epsilon_anneal_time="$anneal" --set run.t_max="$tmax" \
        --set run.test_interval=$((tmax / 20)) --set run.checkpoint_interval="$tmax"
done
sweep --out "$out/schedule-uniform-t5000" --set learner.epsilon_finish=1.0
annealed --out "$out/kl_coef" --set learner.epsilon_anneal_time=2500 --grid "$KL=0.1,0.3,3,10"
sweep --out "$out/beta-uniform" --grid "$BETA=0.01,0.1,0.3" --set learner.epsilon_finish=1.0
annealed --out "$out/instructor_temperature" --set learner.epsilon_anneal_time=2500 \
    --grid "$TEMP=0.1,0.3,1,3,10"
for d in "$out"/*/; do "$ovi" aggregate "$d" > "$d/aggregate.txt" 2>&1 || true; done
echo "study finished: $out"
