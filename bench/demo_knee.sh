#!/usr/bin/env bash
# The demo navigator's training budget: GP against iterations, on held-out games of the training houses.
#   bench/demo_knee.sh OUT [STAGES]            (STAGES: "200 400 600 800 1000")
#   DATA=DIR bench/demo_knee.sh OUT            the real houses (DIR: the real data root) instead of the generated world
# Makes the demo's games as `navchat demo` does (the generated world and three scripted dialogues a training
# set-up; or the real set-ups, their games ending with an arrival exchange), trains one navigator as the demo does (QA_{1:i-1}, per
# exchange, lr $LR) in stages, keeps the checkpoint after each (OUT/at-N), and evaluates each on the first
# $LIMIT val_seen games (train houses, games not trained on) with the scripted guide at N=1 through
# `navchat up`: one JSON line per stage in OUT/knee.jsonl (GP, ceiling, GP/ceiling, success, stop rate,
# training seconds). Resumable: finished stages and evaluations are kept. TRAIN_FLAGS: more `navchat train
# navigator` flags (e.g. "--hidden 256"). ARRIVAL=1: the generated world's training games end with an arrival
# exchange too (as the real houses' always do).
set -euo pipefail
OUT=$1 STAGES=${2:-"200 400 600 800 1000"}
LR=${LR:-5e-4} LIMIT=${LIMIT:-60} NAVCHAT=${NAVCHAT:-build/clients/navchat} TRAIN_FLAGS=${TRAIN_FLAGS:-}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
say() { echo "[demo_knee $(date +%T)] $*" >&2; }

# HELD: the val_seen games that no training game shares a set-up with — `world script`'s own val_seen (the
# generated world's val_seen set-ups are in world3's training games: 42 of its 47).
if [[ -n ${DATA:-} ]]; then
  EVAL=$OUT/real TRAIN=$OUT/real3 HELD=$OUT/real
  [[ -f $EVAL/cvdn/val_seen.json ]] || "$NAVCHAT" world script --data "$DATA" --out "$EVAL" --seed 1 --arrival-exchange > /dev/null
  [[ -f $TRAIN/cvdn/train.json ]] ||
    "$NAVCHAT" world script --data "$DATA" --out "$TRAIN" --seed 1 --games-per-setup 3 --arrival-exchange > /dev/null
else
  EVAL=$OUT/world TRAIN=$OUT/world3 HELD=$OUT/world3
  [[ -f $EVAL/cvdn/val_seen.json ]] || "$NAVCHAT" world generate --out "$EVAL" > /dev/null
  [[ -f $TRAIN/cvdn/train.json ]] ||
    "$NAVCHAT" world script --data "$EVAL" --out "$TRAIN" --games-per-setup 3 ${ARRIVAL:+--arrival-exchange} > /dev/null
fi

evaluate() {  # evaluate CKPT OUTDIR: one JSON line
  local ck=$1 dir=$2 logs=$2.logs up coordinator
  rm -rf "$logs" && mkdir -p "$logs"
  "$NAVCHAT" up --data "$HELD" --navigator-policy "learned:$ck" --log-dir "$logs" > "$logs/up.out" 2> "$logs/up.err" &
  up=$!
  for _ in $(seq 120); do [[ -s $logs/up.out ]] && break; sleep 1; done
  coordinator=$(/usr/bin/python3 -c "import json,sys; print(json.loads(open(sys.argv[1]).readline())['coordinator'])" "$logs/up.out")
  "$NAVCHAT" eval --coordinator "$coordinator" --token-file "$logs/tokens.json" --split val_seen --history all \
    --limit "$LIMIT" --parallel 2 --quiet --resume --out "$dir" > "$dir.table"
  kill "$up" && wait "$up" || true
}

trained=0  # training seconds so far (evaluations not counted)
for it in $STAGES; do
  if [[ ! -d $OUT/at-$it ]]; then
    say "training to $it iterations"
    t0=$(date +%s)
    # shellcheck disable=SC2086  # TRAIN_FLAGS: words
    "$NAVCHAT" train navigator --data "$TRAIN" --history all --examples exchange --iterations "$it" --lr "$LR" \
      --log-every 100 --out "$OUT/run" --resume $TRAIN_FLAGS >> "$OUT/train.log" 2>&1
    cp -r "$OUT/run" "$OUT/at-$it.tmp" && mv "$OUT/at-$it.tmp" "$OUT/at-$it"
    echo "$(( trained + $(date +%s) - t0 ))" > "$OUT/at-$it/train_seconds"
  fi
  trained=$(cat "$OUT/at-$it/train_seconds")
  if ! grep -q "\"iterations\": $it," "$OUT/knee.jsonl" 2> /dev/null; then
    say "evaluating at-$it on val_seen"
    evaluate "$OUT/at-$it" "$OUT/eval-$it"
    /usr/bin/python3 - "$OUT/eval-$it/games.jsonl" "$it" "$(cat "$OUT/at-$it/train_seconds")" >> "$OUT/knee.jsonl" <<'PY'
import json, sys
games = [json.loads(l) for l in open(sys.argv[1])]
s = [g["record"]["score"] for g in games if g["ok"]]
stopped = sum(g["record"]["end_reason"] == "stopped" for g in games if g["ok"]) / len(s)
ceiling = sum(x["ceiling"] for x in s) / len(s)
gp = sum(x.get("goal_progress", 0) for x in s) / len(s)
print(json.dumps({"iterations": int(sys.argv[2]), "games": len(s), "gp": round(gp, 2), "ceiling": round(ceiling, 2),
                  "of_ceiling": round(gp / ceiling, 3), "success": round(sum(bool(x.get("success")) for x in s) / len(s), 3),
                  "stopped": round(stopped, 3), "train_seconds_so_far": int(sys.argv[3])}))
PY
    tail -n 1 "$OUT/knee.jsonl"
  fi
done
