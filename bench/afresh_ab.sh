#!/usr/bin/env bash
# A per-exchange navigator played two ways on one split: as trained (each exchange afresh from the new
# dialogue's encoding) and carrying its decoder state across exchanges (a copy of the checkpoint whose
# manifest says "examples": "game"); the scripted guide, N=1, the checkpoint's own condition.
#   bench/afresh_ab.sh NAV_CKPT SPEAKER_CKPT DATA OUT [SPLIT] [LIMIT]
set -euo pipefail
NAV=$1 SPEAKER=$2 DATA=$3 OUT=$4 SPLIT=${5:-val_seen} LIMIT=${6:-30}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
rm -rf "$OUT" && mkdir -p "$OUT"
cp -r "$NAV" "$OUT/carry-ckpt"
sed -i 's/"examples": "exchange"/"examples": "game"/' "$OUT/carry-ckpt/manifest.json"
cond=$(sed -n 's/.*"history": "\([^"]*\)".*/\1/p' "$NAV/manifest.json")
for way in afresh carry; do
  ckpt=$NAV
  [[ $way == carry ]] && ckpt=$OUT/carry-ckpt
  "$NAVCHAT" up --data "$DATA" --hidden-splits "$SPLIT" --navigator-policy "learned:$ckpt" \
    --questioner "learned:$SPEAKER" --guide-policy scripted --log-dir "$OUT/$way/logs" > "$OUT/$way.up.json" &
  up=$!
  until grep -q coordinator "$OUT/$way.up.json" 2>/dev/null; do kill -0 $up; sleep 0.2; done
  coord=$(sed 's/.*"coordinator":"\([^"]*\)".*/\1/' "$OUT/$way.up.json")
  "$NAVCHAT" eval --coordinator "$coord" --token-file "$OUT/$way/logs/tokens.json" --split "$SPLIT" \
    --history "$cond" --limit "$LIMIT" --parallel 2 --quiet --out "$OUT/$way" > /dev/null
  /usr/bin/python3 -c "import json,sys; c=json.load(open(sys.argv[1]))['conditions'][0]; print(sys.argv[2],
    'GP %.2f oracle GP %.2f success %.1f %%' % (c['goal_progress'], c['oracle_goal_progress'], 100 * c['success_rate']))" \
    "$OUT/$way/summary.json" "$way"
  kill -INT $up
  wait $up
done
