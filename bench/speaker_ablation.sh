#!/usr/bin/env bash
# The speaker's ablation at identical states (docs/evaluation.md#the-learned-guide): speakers pretrained on
# the scripted training games under each VARIANT, each scored by `navchat train bleu` on the scripted
# val_seen games (the same states the scripted questioner and guide spoke from: BLEU, exact matches, the
# first direction and next room named, distinct answers) at every count of COUNTS; no unseen house is read.
#   bench/speaker_ablation.sh TRAIN_OUT OUT
# TRAIN_OUT is bench/train_real.sh's folder (its real3 training games, its real val_seen games).
# VARIANTS: NAME=ARGS;... (default: the recipe's speaker, the one before 0f272ac and the ones between); COUNTS: the
# iteration counts scored (one resumed run a variant, each count's checkpoint scored as it is reached).
# PARALLEL variants at once, one LibTorch thread each. Resumable. Writes OUT/<variant>/bleu.jsonl (one
# line a count) and OUT/table.md.
set -euo pipefail
T=$1 OUT=$2
VARIANTS=${VARIANTS:-"old-recipe=--answer-views navigator+path --lr 1e-4;relative=--answer-views relative --lr 1e-4;recipe=--answer-views relative --lr 1e-3;navigator+path-lr1e-3=--answer-views navigator+path --lr 1e-3"}
COUNTS=${COUNTS:-"1000 3000"} PARALLEL=${PARALLEL:-2}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
G=$T/real3
mkdir -p "$OUT"
variant() {  # variant NAME ARGS: train to each count, score each
  local name=$1 args=$2 dir=$OUT/$1
  mkdir -p "$dir"
  for n in $COUNTS; do
    if grep -q "\"iterations\":$n," "$dir/bleu.jsonl" 2>/dev/null; then continue; fi
    # shellcheck disable=SC2086
    "$NAVCHAT" train speaker --data "$G" --vocab-episodes "$G/ndh/val_seen_train.json" $args --iterations "$n" \
      --out "$dir/ckpt" --resume > "$dir/train-$n.log" 2>&1
    "$NAVCHAT" train bleu --data "$T/real" --speaker "$dir/ckpt" --episodes "$T/real/cvdn/val_seen.json" \
      --pairs "$dir/pairs-$n.jsonl" 2> /dev/null |
      /usr/bin/python3 -c 'import json,sys; j=json.loads(sys.stdin.read()); j["iterations"]=int(sys.argv[1]); j["variant"]=sys.argv[2]; print(json.dumps(j, separators=(",", ":")))' "$n" "$name" \
      >> "$dir/bleu.jsonl"
    echo "[speaker_ablation] $name: $n iterations scored" >&2
  done
}
IFS=';' read -ra specs <<< "$VARIANTS"
running=0
for spec in "${specs[@]}"; do
  variant "${spec%%=*}" "${spec#*=}" &
  running=$((running + 1))
  if [ "$running" -ge "$PARALLEL" ]; then wait -n; running=$((running - 1)); fi
done
wait
/usr/bin/python3 - "$OUT" <<'PY'
import glob, json, os, sys
rows = [json.loads(l) for f in sorted(glob.glob(os.path.join(sys.argv[1], "*", "bleu.jsonl"))) for l in open(f)]
out = ["| speaker | iterations | answer BLEU | exact % | first direction % | next room % | distinct answers | vocabulary | question BLEU | distinct questions |",
       "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
for r in sorted(rows, key=lambda r: (r["variant"], r["iterations"])):
    a, q = r["answer_scores"], r["question_scores"]
    out.append(f"| {r['variant']} | {r['iterations']} | {r['bleu_answers']:.1f} | {100*a['exact_match']:.1f} | "
               f"{100*a['direction_accuracy']:.1f} | {100*a['room_accuracy']:.1f} | {a['distinct']} of {r['answers']} | "
               f"{a['vocabulary']} | {r['bleu_questions']:.1f} | {q['distinct']} |")
tmp = os.path.join(sys.argv[1], ".table.md.tmp")
open(tmp, "w").write("\n".join(out) + "\n")
os.replace(tmp, os.path.join(sys.argv[1], "table.md"))
print("\n".join(out))
PY
