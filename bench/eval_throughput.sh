#!/usr/bin/env bash
# Evaluation throughput and where the time goes: `navchat eval` straight against the simulator and the two
# agents of one `navchat up` stack (no coordinator), so it can report the time it spent waiting on each.
#   bench/eval_throughput.sh WORLD NAV_CKPT SPEAKER_CKPT OUT [N1_LIMIT] [N3_LIMIT]
set -euo pipefail
WORLD=$1 NAV=$2 SPEAKER=$3 OUT=$4 N1=${5:-32} N3=${6:-8}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
rm -rf "$OUT" && mkdir -p "$OUT"
"$NAVCHAT" up --data "$WORLD" --hidden-splits val_unseen --navigator-policy "learned:$NAV" --questioner "learned:$SPEAKER" \
  --guide-policy scripted --log-dir "$OUT/logs" > "$OUT/up.json" &
up=$!
trap 'kill -INT $up; wait $up' EXIT
until grep -q coordinator "$OUT/up.json" 2>/dev/null; do kill -0 $up; sleep 0.2; done
get() { sed "s/.*\"$1\":\"\\([^\"]*\\)\".*/\\1/" "$OUT/up.json"; }
for n in 1 3; do
  limit=$N1; [[ $n == 3 ]] && limit=$N3
  "$NAVCHAT" eval --sim "$(get simulator)" --navigator "$(get navigator)" --guide "$(get guide)" \
    --navigator-token-file "$OUT/logs/tokens.json" --token-file "$OUT/logs/tokens.json" --split val_unseen \
    --branches $n --limit $limit --out "$OUT/N$n" --quiet | tail -2
done
