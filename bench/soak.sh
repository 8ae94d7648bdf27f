#!/usr/bin/env bash
# Load and soak on loopback: navchat-sim on the built-in world, then navchat_soak drives SESSIONS concurrent
# sessions from THREADS client threads for SECONDS (default 600), and the server's resident memory is read at
# the start, middle and end. Prints (and writes to OUT, if given) one JSON line; exits 1 on any failed call
# or when the memory at the end is over 1.25x the middle (goal: flat).
#   bench/soak.sh [SECONDS] [OUT]        (SESSIONS=1000 THREADS=64 BUILD=build)
set -euo pipefail
SECONDS_=${1:-600} OUT=${2:-}
BUILD=${BUILD:-build} SESSIONS=${SESSIONS:-1000} THREADS=${THREADS:-64}
dir=$(mktemp -d /tmp/navchat_soak.XXXXXX)
token=soak-navigator-$(head -c 8 /dev/urandom | od -An -tx1 | tr -d ' \n')
"$BUILD/server/navchat-sim" --address 127.0.0.1:0 --credential "navigator:soak:$token" \
  --max-sessions 20000 --max-sessions-per-credential 20000 > "$dir/sim.json" 2> "$dir/sim.log" &
sim=$!
trap 'kill -TERM $sim 2>/dev/null; wait $sim 2>/dev/null || true; rm -rf "$dir"' EXIT
for _ in $(seq 100); do [[ -s $dir/sim.json ]] && break; sleep 0.1; done
address=$(sed 's/.*"listening": *"\([^"]*\)".*/\1/' "$dir/sim.json")
result=$("$BUILD/bench/navchat_soak" --sim "$address" --token "$token" --sessions "$SESSIONS" --threads "$THREADS" \
  --seconds "$SECONDS_" --sim-pid $sim) || { echo "$result"; exit 1; }
echo "$result"
[[ -n $OUT ]] && echo "$result" > "$OUT"
/usr/bin/python3 - "$result" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
rss = r["rss_kb"]
flat = rss["end"] <= 1.25 * rss["middle"]
print("soak: %d calls, %d errors, %.0f calls/s, p50 %.0f us, p99 %.0f us, RSS %d -> %d -> %d kB (%s)" % (
    r["calls"], r["errors"], r["calls_per_s"], r["latency_p50_us"], r["latency_p99_us"], rss["start"], rss["middle"],
    rss["end"], "flat" if flat else "GROWING"))
sys.exit(0 if r["errors"] == 0 and flat else 1)
PY
