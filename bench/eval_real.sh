#!/usr/bin/env bash
# The real-house results table of docs/evaluation.md#results, from bench/train_real.sh's checkpoints:
#   bench/eval_real.sh TRAIN_OUT OUT [N3_LIMIT]
# For each split (SPLITS: the scripted games of real val_seen and val_unseen, TRAIN_OUT/real), each
# per-condition navigator (CONDS) under its own condition, each guide (GUIDES: scripted, or a speaker
# checkpoint of TRAIN_OUT/ckpt), N=1 and — for N3_CONDS, on the first N3_LIMIT games (0: all) — N=3, one
# `navchat up` stack and one `navchat eval` into OUT/<split>~<guide>~N<n>~<condition>/ (N=3: the guides
# N3_GUIDES), PARALLEL games at once (8; the navigator batches their encodings). The questions come
# from QUESTIONER. Also the shortest-path teacher (the split's ceiling) and each speaker's BLEU against
# the held-out human NDH games (OUT/bleu~<speaker>.json). Finished runs are kept (eval --resume).
# EVAL_ARGS: more `navchat eval` flags for every run (e.g. --branch-entropy 0.5), UP_ARGS more `navchat up`
# flags (e.g. --speaker-max-batch 256); TEACHER=0 skips the
# teacher's run, BLEU=0 the speakers' BLEU (bench/branch_when.sh does both).
# Then: /usr/bin/python3 bench/eval_real_md.py OUT
set -euo pipefail
T=$1 OUT=$2 N3_LIMIT=${3:-0}
SPLITS=${SPLITS:-"val_seen val_unseen"} CONDS=${CONDS:-"target last-qa all"} N3_CONDS=${N3_CONDS:-all}
GUIDES=${GUIDES:-"scripted speaker-scripted"} N3_GUIDES=${N3_GUIDES:-scripted} QUESTIONER=${QUESTIONER:-speaker-scripted} BRANCHES=${BRANCHES:-"1 3"}
PARALLEL=${PARALLEL:-8} EVAL_ARGS=${EVAL_ARGS:-} UP_ARGS=${UP_ARGS:-} TEACHER=${TEACHER:-1} BLEU=${BLEU:-1}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
DATA=$T/real
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
mkdir -p "$OUT"

run() {  # run SPLIT GUIDE N CONDITION NAVIGATOR_POLICY LIMIT NAME
  local split=$1 guide=$2 n=$3 cond=$4 nav=$5 limit=$6 dir="$OUT/$7"
  local policy=scripted
  [[ $guide != scripted ]] && policy="learned:$T/ckpt/$guide"
  if [[ -f $dir/summary.json ]]; then echo "[eval_real] $7: done" >&2; return; fi
  mkdir -p "$dir"
  rm -f "$dir/up.json"
  # The split's goals stay on the server, except for the teacher (the ceiling), an oracle that reads the
  # planner view, which the simulator never gives for a hidden split.
  local hidden=(--hidden-splits "$split")
  [[ $nav == teacher ]] && hidden=()
  # shellcheck disable=SC2086  # UP_ARGS: words
  "$NAVCHAT" up --data "$DATA" "${hidden[@]}" --navigator-policy "$nav" $UP_ARGS \
    --questioner "learned:$T/ckpt/$QUESTIONER" --guide-policy "$policy" --log-dir "$dir/logs" > "$dir/up.json" &
  local up=$!
  until grep -q coordinator "$dir/up.json" 2>/dev/null; do kill -0 $up || exit 1; sleep 0.2; done
  local coord start
  coord=$(sed 's/.*"coordinator":"\([^"]*\)".*/\1/' "$dir/up.json")
  local before=0
  [[ -f $dir/games.jsonl ]] && before=$(wc -l < "$dir/games.jsonl")
  start=$(date +%s%N)
  # shellcheck disable=SC2086  # EVAL_ARGS: words
  "$NAVCHAT" eval --coordinator "$coord" --token-file "$dir/logs/tokens.json" --split "$split" --history "$cond" \
    --branches "$n" --limit "$limit" --out "$dir" --resume --parallel "$PARALLEL" --quiet $EVAL_ARGS \
    --references "$DATA/cvdn/$split.json" | tee "$dir/table.txt"
  echo "{\"wall_ms\": $(( ($(date +%s%N) - start) / 1000000 )), \"played\": $(( $(wc -l < "$dir/games.jsonl") - before ))}" \
    > "$dir/wall.json"
  kill -INT $up
  wait $up
}

for split in $SPLITS; do
  [[ $TEACHER == 1 ]] && run "$split" scripted 1 all teacher 0 "$split~scripted~N1~teacher"
  for n in $BRANCHES; do
    for cond in $CONDS; do
      [[ $n != 1 && " $N3_CONDS " != *" $cond "* ]] && continue
      lim=0 guides=$GUIDES
      [[ $n != 1 ]] && lim=$N3_LIMIT guides=$N3_GUIDES
      for g in $guides; do
        run "$split" "$g" "$n" "$cond" "learned:$T/ckpt/nav-$cond" "$lim" "$split~$g~N$n~$cond"
      done
    done
  done
done
for s in speaker-scripted speaker; do
  [[ $BLEU == 1 ]] || break
  [[ -f $OUT/bleu~$s.json ]] || "$NAVCHAT" train bleu --data "$DATA" --speaker "$T/ckpt/$s" \
    --episodes "$DATA/ndh/val_seen_heldout.json" > "$OUT/bleu~$s.json"
done
