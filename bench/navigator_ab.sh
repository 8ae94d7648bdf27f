#!/usr/bin/env bash
# Two navigator servers on one simulator and guide, as a ratio in one run: `navchat up`'s navigator (its
# defaults) and a second one started with FLAGS, the same N=3 games through each, alternately, twice each,
# then whether their results files agree.
#   bench/navigator_ab.sh DATA NAV_CKPT OUT GAMES SPLIT FLAGS...
# e.g. FLAGS "--history-cache 0" (bench/history_cache.sh) or "--batch-workers 1".
set -euo pipefail
DATA=$1 NAV=$2 OUT=$3 N3=$4 SPLIT=$5
shift 5
BUILD=${BUILD:-build}
NAVCHAT=$BUILD/clients/navchat
rm -rf "$OUT" && mkdir -p "$OUT"
"$NAVCHAT" up --data "$DATA" --hidden-splits "$SPLIT" --navigator-policy "learned:$NAV" --guide-policy scripted \
  --log-dir "$OUT/logs" > "$OUT/up.json" &
up=$!
"$BUILD/agents/navchat-navigator" --address 127.0.0.1:0 --sim "$(until grep -q coordinator "$OUT/up.json" 2>/dev/null; do sleep 0.2; done; sed 's/.*"simulator":"\([^"]*\)".*/\1/' "$OUT/up.json")" \
  --data "$DATA" --policy "learned:$NAV" "$@" > "$OUT/flags.json" 2> "$OUT/flags.log" &
nav0=$!
trap 'kill $nav0; kill -INT $up; wait $up' EXIT
until grep -q listening "$OUT/flags.json" 2>/dev/null; do kill -0 $nav0; sleep 0.2; done
get() { sed "s/.*\"$1\":\"\\([^\"]*\\)\".*/\\1/" "$2"; }
other=$(sed 's/.*"listening": "\([^"]*\)".*/\1/' "$OUT/flags.json")
cond=$(sed -n 's/.*"history": "\([^"]*\)".*/\1/p' "$NAV/manifest.json")
for round in 1 2; do
  for which in defaults flags; do
    nav=$(get navigator "$OUT/up.json"); [[ $which == flags ]] && nav=$other
    start=$(date +%s%N)
    "$NAVCHAT" eval --sim "$(get simulator "$OUT/up.json")" --navigator "$nav" --guide "$(get guide "$OUT/up.json")" \
      --navigator-token-file "$OUT/logs/tokens.json" --token-file "$OUT/logs/tokens.json" --split "$SPLIT" \
      --history "$cond" --branches 3 --limit "$N3" --out "$OUT/$which-$round" --quiet > /dev/null
    echo "$which ($([[ $which == flags ]] && echo "$*" || echo "navchat up's")) round $round: $(( ($(date +%s%N) - start) / 1000000 )) ms for $N3 N=3 games"
  done
done
for round in 1 2; do
  cmp -s "$OUT/defaults-$round/results_$cond.json" "$OUT/flags-$round/results_$cond.json" && echo "round $round: same results files"
done
