#!/usr/bin/env bash
# The paper's training comparison from bench/train_real.sh's checkpoints (docs/evaluation.md#rmm-training-and-the-data-augmentation-baseline):
#   bench/train_rmm.sh TRAIN_OUT OUT
# for each condition of CONDITIONS ("all last-qa target"), from the pretrained navigator nav-<condition>
# and the human-fine-tuned speaker: the data-augmentation baseline OUT/da-<condition> (its first DA_GAMES
# training games, 100) and RMM fine-tuning OUT/rmm-<condition> (RMM_ITERS iterations of 10 games, N=3,
# validation GP on 40 val_seen games every 5). Resumable: finished runs are skipped, an interrupted RMM
# run goes on from its last checkpoint. Each run's wall time in OUT/<run>.wall.json, its log in OUT/<run>.log.
set -euo pipefail
T=$1 OUT=$2
CONDITIONS=${CONDITIONS:-all last-qa target} DA_GAMES=${DA_GAMES:-100} RMM_ITERS=${RMM_ITERS:-15}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
mkdir -p "$OUT"
say() { echo "[train_rmm $(date +%T)] $*" >&2; }
run() {  # run NAME ARGS...: one resumable training into OUT/NAME, timed
  local name=$1
  shift
  if [[ -f $OUT/$name.wall.json ]]; then say "$name: done"; return; fi
  say "$name: $*"
  local start
  start=$(date +%s%N)
  "$NAVCHAT" train "$@" --out "$OUT/$name" --resume 2>&1 | tee -a "$OUT/$name.log" | sed -u "s/^/[$name] /" >&2
  echo "{\"wall_ms\": $(( ($(date +%s%N) - start) / 1000000 ))}" > "$OUT/$name.wall.json"
}
for cond in $CONDITIONS; do
  common=(--data "$T/real3" --navigator "$T/ckpt/nav-$cond" --speaker "$T/ckpt/speaker")
  run "da-$cond" da "${common[@]}" --games "$DA_GAMES"
  run "rmm-$cond" rmm "${common[@]}" --speaker-episodes "$T/real3/ndh/val_seen_train.json" \
    --iterations "$RMM_ITERS" --val-every 5 --val-games 40
done
say "done"
