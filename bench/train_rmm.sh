#!/usr/bin/env bash
# The paper's training comparison from bench/train_real.sh's checkpoints (docs/evaluation.md#rmm-training-and-the-data-augmentation-baseline):
#   bench/train_rmm.sh TRAIN_OUT OUT
# for each condition of CONDITIONS ("all last-qa target") and seed of SEEDS ("1"), from the pretrained
# navigator nav-<condition> and the human-fine-tuned speaker: the data-augmentation baseline
# OUT/da-<condition> (its first DA_GAMES training games, 100) and RMM fine-tuning OUT/rmm-<condition>
# (RMM_ITERS iterations of 10 games, N=3, validation on 40 val_seen games every 5: GP, and the speaker's
# language — the games' vocabulary, BLEU at the scripted games' identical states and against the held-out
# human NDH games). Seeds other than 1 name their runs <run>-s<seed>. SPEAKER_KL sets RMM's
# --speaker-kl-weight (the anchor to the pretrained speaker; empty: the trainer's default); SUFFIX is added
# to every RMM run's name, to keep runs of other settings apart (DA does not train the speaker: its runs
# are shared; RUNS="rmm" leaves them out). SPEAKER_EPISODES: the dialogues of RMM's speaker cross-entropy
# (default the human NDH training games; "$T/real3/cvdn/train.json $T/real3/ndh/val_seen_train.json" adds
# the scripted games it was pretrained on). Resumable: finished runs are skipped, an interrupted RMM run goes on from its last
# checkpoint. Each run's wall time in OUT/<run>.wall.json, its log in OUT/<run>.log, its curves in
# OUT/<run>/progress.jsonl (`navchat plot --progress`).
set -euo pipefail
T=$1 OUT=$2
CONDITIONS=${CONDITIONS:-all last-qa target} DA_GAMES=${DA_GAMES:-100} RMM_ITERS=${RMM_ITERS:-15}
SEEDS=${SEEDS:-1} SPEAKER_KL=${SPEAKER_KL:-} SUFFIX=${SUFFIX:-} RUNS=${RUNS:-da rmm}
SPEAKER_EPISODES=${SPEAKER_EPISODES:-$T/real3/ndh/val_seen_train.json}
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
kl=()
[[ -z $SPEAKER_KL ]] || kl=(--speaker-kl-weight "$SPEAKER_KL")
for seed in $SEEDS; do
  s=""
  [[ $seed == 1 ]] || s="-s$seed"
  for cond in $CONDITIONS; do
    common=(--data "$T/real3" --navigator "$T/ckpt/nav-$cond" --speaker "$T/ckpt/speaker" --seed "$seed")
    [[ " $RUNS " != *" da "* ]] || run "da-$cond$s" da "${common[@]}" --games "$DA_GAMES"
    [[ " $RUNS " != *" rmm "* ]] || run "rmm-$cond$s$SUFFIX" rmm "${common[@]}" --speaker-episodes $SPEAKER_EPISODES \
      --iterations "$RMM_ITERS" --val-every 5 --val-games 40 --human-val "$T/real3/ndh/val_seen_heldout.json" \
      "${kl[@]}"
  done
done
say "done"
