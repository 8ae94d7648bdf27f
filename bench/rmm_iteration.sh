#!/usr/bin/env bash
# One RMM training iteration (everything the loop does: play a batch of games with branch rollouts,
# learn from the followed trajectories, step both optimizers), against the same iteration without
# branching (N=1) in the same run:
#   bench/rmm_iteration.sh TRAIN_OUT [ITERATIONS]      (TRAIN_OUT: bench/train_real.sh's output)
# Prints each iteration's phases (play, forward, backward) and where the play's time went (the
# navigator's batcher: encodings and decoder steps; the speaker's questions and answers), then the
# mean seconds an iteration and the ratio N=3 / N=1. CONDITION (all), BATCH (10), N (3); ARGS: more
# `navchat train rmm` flags for both runs; AB: flags of a third run, N=3 with them against N=3 without.
set -euo pipefail
T=$1 ITERS=${2:-2}
CONDITION=${CONDITION:-all} BATCH=${BATCH:-10} N=${N:-3} ARGS=${ARGS:-} AB=${AB:-}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1  # many inference threads at once: one BLAS thread each
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
run() {  # run NAME BRANCHES [FLAGS...]
  local name=$1 n=$2
  shift 2
  # shellcheck disable=SC2086  # ARGS: words
  "$NAVCHAT" train rmm --data "$T/real3" --navigator "$T/ckpt/nav-$CONDITION" --speaker "$T/ckpt/speaker" \
    --speaker-episodes "$T/real3/ndh/val_seen_train.json" --branches "$n" --batch "$BATCH" --iterations "$ITERS" \
    --val-every 0 --out "$OUT/$name" $ARGS "$@" 2> "$OUT/$name.log" > /dev/null
  grep "BLAS\|play:" "$OUT/$name.log" | sed "s/^navchat-train:/[$name]/" >&2
  /usr/bin/python3 - "$OUT/$name/progress.jsonl" "$name" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
for r in rows:
    print(f"[{sys.argv[2]}] iteration {r['iteration']}: {r['play_s'] + r['learn_s']:.1f} s (play {r['play_s']:.1f}, "
          f"forward {r['forward_s']:.1f}, backward {r['backward_s']:.1f}), {r['steps']} actions, reward {r['reward']:.1f} m")
print(sum(r['play_s'] + r['learn_s'] for r in rows) / len(rows), file=open(sys.argv[1] + '.mean', 'w'))
PY
}
mean() { cat "$OUT/$1/progress.jsonl.mean"; }
run "N=1" 1
run "N=$N" "$N"
/usr/bin/python3 -c "print(f'iteration, batch $BATCH, condition $CONDITION: N=$N {$(mean "N=$N"):.1f} s, N=1 {$(mean N=1):.1f} s, ratio {$(mean "N=$N") / $(mean N=1):.2f}')"
if [[ -n $AB ]]; then
  # shellcheck disable=SC2086
  run "N=$N $AB" "$N" $AB
  /usr/bin/python3 -c "print(f'N=$N with $AB {$(mean "N=$N $AB"):.1f} s, without {$(mean "N=$N"):.1f} s, ratio {$(mean "N=$N $AB") / $(mean "N=$N"):.2f}')"
fi
