#!/usr/bin/env bash
# The evaluation table of docs/evaluation.md: for one dialogue condition and navigator checkpoint (its
# questions from the learned speaker), the scripted and the learned guide, N=1 and N=3, on the generated val_unseen split and the real val_seen
# houses. Each configuration is its own `navchat up` stack; results go to OUT/<data>-<guide>-N<n>-<condition>/.
#   bench/eval_table.sh CONDITION NAV_CKPT SPEAKER_CKPT WORLD REAL_DATA OUT [N3_LIMIT] [REAL_LIMIT] [BRANCHES] [GUIDES]
# (limits: the first episodes of the split; 0: all. BRANCHES "1 3", GUIDES "scripted learned" by default.)
set -euo pipefail
COND=$1 NAV=$2 SPEAKER=$3 WORLD=$4 REAL=$5 OUT=$6 N3_LIMIT=${7:-0} REAL_LIMIT=${8:-0} BRANCHES=${9:-"1 3"}
GUIDES=${10:-"scripted learned"}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
run() {  # run DATA_NAME GUIDE N LIMIT
  local name=$1 guide=$2 n=$3 limit=$4 data episodes=() split refs=()
  if [[ $name == generated ]]; then data=$WORLD split=val_unseen refs=(--references "$WORLD/cvdn/val_unseen.json")
  else data=$REAL split=val_seen episodes=(--episodes "val_seen=$REAL/ndh/val_seen.json"); fi
  local dir="$OUT/$name-${guide%%:*}-N$n-$COND"
  mkdir -p "$dir"
  rm -f "$dir/up.json"
  "$NAVCHAT" up --data "$data" "${episodes[@]}" --hidden-splits "$split" --navigator-policy "learned:$NAV" \
    --questioner "learned:$SPEAKER" \
    --guide-policy "$guide" --log-dir "$dir/logs" > "$dir/up.json" &
  local up=$!
  until grep -q coordinator "$dir/up.json" 2>/dev/null; do kill -0 $up || exit 1; sleep 0.2; done
  local coord; coord=$(sed 's/.*"coordinator":"\([^"]*\)".*/\1/' "$dir/up.json")
  "$NAVCHAT" eval --coordinator "$coord" --token-file "$dir/logs/tokens.json" --split "$split" --history "$COND" \
    --branches "$n" --limit "$limit" --out "$dir" --resume --parallel 2 --quiet "${refs[@]}" | tee "$dir/table.txt"
  kill -INT $up; wait $up
}
for n in $BRANCHES; do
  for g in $GUIDES; do
    guide=scripted; [[ $g == learned ]] && guide="learned:$SPEAKER"
    lim=0; [[ $n != 1 ]] && lim=$N3_LIMIT
    run generated "$guide" "$n" "$lim"
    rlim=$REAL_LIMIT; [[ $n != 1 && $N3_LIMIT != 0 ]] && rlim=$N3_LIMIT
    run real "$guide" "$n" "$rlim"
  done
done
