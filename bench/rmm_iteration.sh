#!/usr/bin/env bash
# One RMM training iteration (everything the loop does: play a batch of games with branch rollouts,
# learn from the followed trajectories, step both optimizers), against the same iteration without
# branching (N=1) in the same run:
#   bench/rmm_iteration.sh TRAIN_OUT [ITERATIONS]      (TRAIN_OUT: bench/train_real.sh's output)
# Prints each iteration's phases (play, forward, backward) and where the play's time went (the
# navigator's batcher: encodings and decoder steps; the speaker's questions and answers), then the
# mean seconds an iteration and the ratio N=3 / N=1. CONDITION (all), BATCH (10), N (3).
set -euo pipefail
T=$1 ITERS=${2:-2}
CONDITION=${CONDITION:-all} BATCH=${BATCH:-10} N=${N:-3}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1  # many inference threads at once: one BLAS thread each
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
run() {  # run BRANCHES
  "$NAVCHAT" train rmm --data "$T/real3" --navigator "$T/ckpt/nav-$CONDITION" --speaker "$T/ckpt/speaker" \
    --speaker-episodes "$T/real3/ndh/val_seen_train.json" --branches "$1" --batch "$BATCH" --iterations "$ITERS" \
    --val-every 0 --out "$OUT/n$1" 2> "$OUT/n$1.log" > /dev/null
  grep "BLAS\|play:" "$OUT/n$1.log" | sed "s/^navchat-train:/[N=$1]/" >&2
  /usr/bin/python3 - "$OUT/n$1/progress.jsonl" "$1" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
for r in rows:
    print(f"[N={sys.argv[2]}] iteration {r['iteration']}: {r['play_s'] + r['learn_s']:.1f} s (play {r['play_s']:.1f}, "
          f"forward {r['forward_s']:.1f}, backward {r['backward_s']:.1f}), {r['steps']} actions, reward {r['reward']:.1f} m")
print(sum(r['play_s'] + r['learn_s'] for r in rows) / len(rows), file=open(sys.argv[1] + '.mean', 'w'))
PY
}
run 1
run "$N"
/usr/bin/python3 -c "
import sys
base, rmm = (float(open(f'$OUT/n{n}/progress.jsonl.mean').read()) for n in (1, $N))
print(f'iteration, batch $BATCH, condition $CONDITION: N=$N {rmm:.1f} s, N=1 {base:.1f} s, ratio {rmm / base:.2f}')
"
