#!/usr/bin/env bash
# The navigator's history-encoding cache (agents/history_cache.h), as a ratio in one run: N=3 evaluation
# through a navigator with the cache (navchat up's, --history-cache 64) and one without (--history-cache 0),
# on the same simulator and guide, alternately, twice each.
#   bench/history_cache.sh WORLD NAV_CKPT OUT [N3_LIMIT]
set -euo pipefail
WORLD=$1 NAV=$2 OUT=$3 N3=${4:-6}
BUILD=${BUILD:-build}
NAVCHAT=$BUILD/clients/navchat
rm -rf "$OUT" && mkdir -p "$OUT"
"$NAVCHAT" up --data "$WORLD" --hidden-splits val_unseen --navigator-policy "learned:$NAV" --guide-policy scripted \
  --log-dir "$OUT/logs" > "$OUT/up.json" &
up=$!
"$BUILD/agents/navchat-navigator" --address 127.0.0.1:0 --sim "$(until grep -q coordinator "$OUT/up.json" 2>/dev/null; do sleep 0.2; done; sed 's/.*"simulator":"\([^"]*\)".*/\1/' "$OUT/up.json")" \
  --data "$WORLD" --policy "learned:$NAV" --history-cache 0 > "$OUT/uncached.json" 2> "$OUT/uncached.log" &
nav0=$!
trap 'kill $nav0; kill -INT $up; wait $up' EXIT
until grep -q listening "$OUT/uncached.json" 2>/dev/null; do kill -0 $nav0; sleep 0.2; done
get() { sed "s/.*\"$1\":\"\\([^\"]*\\)\".*/\\1/" "$2"; }
uncached=$(sed 's/.*"listening": "\([^"]*\)".*/\1/' "$OUT/uncached.json")
for round in 1 2; do
  for which in cached uncached; do
    nav=$(get navigator "$OUT/up.json"); [[ $which == uncached ]] && nav=$uncached
    start=$(date +%s%N)
    "$NAVCHAT" eval --sim "$(get simulator "$OUT/up.json")" --navigator "$nav" --guide "$(get guide "$OUT/up.json")" \
      --navigator-token-file "$OUT/logs/tokens.json" --token-file "$OUT/logs/tokens.json" --split val_unseen \
      --branches 3 --limit "$N3" --out "$OUT/$which-$round" --quiet > /dev/null
    echo "$which round $round: $(( ($(date +%s%N) - start) / 1000000 )) ms for $N3 N=3 games"
  done
done
for round in 1 2; do
  cmp -s "$OUT/cached-$round/results_all.json" "$OUT/uncached-$round/results_all.json" && echo "round $round: same results files"
done
