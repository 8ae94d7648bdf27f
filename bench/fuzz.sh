#!/usr/bin/env bash
# libFuzzer under ASan + UBSan (bench/sanitize.sh builds the targets with clang-14 in SAN_BUILD): each corpus
# is seeded from the built-in sample (`navchat sample`) and, when DATA is there, from real files read at
# run time (nothing is copied into the repository), then each target runs SECONDS (20). Prints each
# target's executions and the total; exits 1 on a crash, keeping the input in SAN_BUILD/fuzz/crashes/.
# The corpora grow in SAN_BUILD/fuzz/corpus and are kept, so a later run goes on from them. TARGETS picks
# some of the targets (default: all).
#   bench/fuzz.sh [SECONDS] [DATA]         e.g. bench/fuzz.sh 600 ../shared/data
set -euo pipefail
S=${1:-20} DATA=${2:-../shared/data}
B=${SAN_BUILD:-build-san} NAVCHAT=${NAVCHAT:-build/clients/navchat}
bash "$(dirname "$0")/sanitize.sh" fuzz-targets
work=$B/fuzz && mkdir -p "$work/corpus" "$work/crashes"
sample=$work/sample && rm -rf "$sample" && "$NAVCHAT" sample --out "$sample" > /dev/null
seed() {  # seed TARGET FILE...
  mkdir -p "$work/corpus/$1"
  local t=$1; shift
  for f in "$@"; do [[ -f $f ]] && cp "$f" "$work/corpus/$t/$(basename "$f")"; done
  return 0
}
seed fuzz_connectivity "$sample"/matterport/connectivity/*.json
[[ -d $DATA/matterport/connectivity ]] && seed fuzz_connectivity $(ls "$DATA"/matterport/connectivity/*_connectivity.json | head -5)
mkdir -p "$work/corpus/fuzz_annotations"
( cd "$sample/cvdn" && cat house_region_to_panorama.json; printf '\0'; cat house_obj_regions.json; printf '\0'; cat house_target_tuple.json; printf '\0' ) \
  > "$work/corpus/fuzz_annotations/sample" 2> /dev/null || true
seed fuzz_episodes "$sample"/cvdn/*.json
[[ -f $DATA/ndh/val_seen.json ]] && head -c 200000 "$DATA/ndh/val_seen.json" > "$work/corpus/fuzz_episodes/ndh_val_seen_head.json"
[[ -f $DATA/cvdn/val_seen.json ]] && head -c 200000 "$DATA/cvdn/val_seen.json" > "$work/corpus/fuzz_episodes/cvdn_val_seen_head.json"
mkdir -p "$work/corpus/fuzz_session_token" "$work/corpus/fuzz_vocab" "$work/corpus/fuzz_sim_rpc" \
  "$work/corpus/fuzz_http" "$work/corpus/fuzz_web_api"
printf 'POST /api/act?seat=x HTTP/1.1\r\nHost: localhost:8080\r\nTransfer-Encoding: chunked\r\n\r\n5;x\r\nhello\r\n0\r\n\r\n' \
  > "$work/corpus/fuzz_http/chunked"
printf 'GET /api/state?seat=x&since=3 HTTP/1.1\r\nHost: [::1]:80\r\nContent-Length: 0\r\n\r\n' > "$work/corpus/fuzz_http/get"
printf '{"prompt":7,"move":2}' > "$work/corpus/fuzz_web_api/move"
printf '{"prompt":7,"text":"go \\u202eleft \xe2\x80\x8b then"}' > "$work/corpus/fuzz_web_api/text"
printf '{"episode":"0","navigator":"agent","guide":"person"}' > "$work/corpus/fuzz_web_api/create"
printf 'v1.CgJ2MRIBMA.AAAA' > "$work/corpus/fuzz_session_token/shape"
printf 'r1.CAE.AAAA' > "$work/corpus/fuzz_session_token/run"
printf '<PAD>\n<UNK>\n<EOS>\n<BOS>\n<NAV>\n<ORA>\n<TAR>\nthe\nkitchen\nleft\n' > "$work/corpus/fuzz_vocab/small"
printf '\x00\x00\x00\x00\x02\x80\x00\x02\x10\x03\x01\x80\x00\x00\x06\x02\x00\x00\x00' > "$work/corpus/fuzz_sim_rpc/start-act"
export ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
total=0 failed=0
for t in ${TARGETS:-fuzz_connectivity fuzz_annotations fuzz_episodes fuzz_session_token fuzz_vocab fuzz_sim_rpc fuzz_http fuzz_web_api}; do
  log=$work/$t.log
  if "$B/tests/fuzz/$t" -max_total_time="$S" -print_final_stats=1 -max_len=65536 -rss_limit_mb=2048 \
      -artifact_prefix="$work/crashes/$t-" "$work/corpus/$t" > "$log" 2>&1; then status=ok; else status=CRASH; failed=1; fi
  n=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  total=$((total + ${n:-0}))
  echo "$t: ${n:-0} executions, $status"
  [[ $status == ok ]] || tail -30 "$log"
done
echo "fuzz: $total executions in all, $([[ $failed == 0 ]] && echo 'no crash' || echo 'CRASHES in '"$work/crashes")"
exit $failed
