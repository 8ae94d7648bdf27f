#!/usr/bin/env bash
# The four navchat processes by hand: what `navchat up` does, to edit for your own set-up (ports, a real
# data root, checkpoints, TLS, a human guide in place of navchat-guide). Ctrl-C stops them all.
#   deploy/up.sh [DATA_ROOT] [NAVIGATOR_POLICY] [GUIDE_POLICY]
#   e.g. deploy/up.sh world learned:ckpt/nav learned:ckpt/speaker
set -euo pipefail
BUILD=${BUILD:-build}
DATA=${1:-world}                 # a generated world (navchat world generate --out world) or ../shared/data
NAV_POLICY=${2:-teacher}         # teacher | random | forward | learned:CKPT
GUIDE_POLICY=${3:-scripted}      # scripted | learned:CKPT | human (a person: navchat human guide, below)
LOGS=${LOGS:-navchat-logs}
SIM_PORT=${SIM_PORT:-50051} NAV_PORT=${NAV_PORT:-50052} GUIDE_PORT=${GUIDE_PORT:-50053} COORD_PORT=${COORD_PORT:-50054}
mkdir -p "$LOGS" && chmod 700 "$LOGS"
umask 077                        # every file below: its owner's only
token() { head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n'; }
sha256() { printf '%s' "$1" | sha256sum | cut -d' ' -f1; }
NAV=$(token) GUIDE=$(token) EVAL=$(token) ADMIN=$(token) ORACLE=$(token)
# Least privilege (docs/security.md): the tokens in clear are in tokens.json (yours: navchat eval, navchat
# human) and in the token file of the one process that presents each; the servers check callers against
# hashes. navchat-sim: credentials.json (every credential, hashed) and the token key; the agents and the
# coordinator: callers.json (hashed, no admin); the guide guide.token, the coordinator navigator.token, the
# teacher oracle.token; no process gets the evaluator or admin token. game-token-key (the navigator's
# per-game tokens): the simulator and the coordinator only; token-key (states, run ids): the simulator only.
printf '%s\n' "$NAV" > "$LOGS/navigator.token"; printf '%s\n' "$GUIDE" > "$LOGS/guide.token"
printf '%s\n' "$ORACLE" > "$LOGS/oracle.token"; token > "$LOGS/token-key"; token > "$LOGS/game-token-key"
printf '{"navigator": "%s", "guide": "%s", "evaluator": "%s", "admin": "%s"}\n' "$NAV" "$GUIDE" "$EVAL" "$ADMIN" > "$LOGS/tokens.json"
CALLERS='  {"name": "coordinator", "role": "navigator", "token_sha256": "'$(sha256 "$NAV")'"},
  {"name": "guide", "role": "guide", "token_sha256": "'$(sha256 "$GUIDE")'", "trusted": true},
  {"name": "eval", "role": "evaluator", "token_sha256": "'$(sha256 "$EVAL")'"},
  {"name": "oracle", "role": "guide", "token_sha256": "'$(sha256 "$ORACLE")'", "oracle": true}'
printf '{"credentials": [\n%s]}\n' "$CALLERS" > "$LOGS/callers.json"
printf '{"credentials": [\n%s,\n  {"name": "admin", "role": "admin", "token_sha256": "%s"}]}\n' "$CALLERS" "$(sha256 "$ADMIN")" \
  > "$LOGS/credentials.json"
chmod 600 "$LOGS"/*.json "$LOGS"/*.token "$LOGS/token-key" "$LOGS/game-token-key"  # files an older run left keep their mode
rm -rf "$LOGS/ledger" && mkdir "$LOGS/ledger"  # this stack's: the runs it claims were signed with its key

pids=()
stop() { trap - EXIT; trap '' INT TERM; for ((i=${#pids[@]}-1; i>=0; i--)); do kill -TERM "${pids[i]}" 2>/dev/null || true; wait "${pids[i]}" 2>/dev/null || true; done; exit 0; }
trap stop EXIT INT TERM
# start NAME CMD...: runs it in the background, stderr to NAME.log, and waits for its {"listening": ...} line.
start() {
  local name=$1; shift
  : > "$LOGS/$name.out"
  "$@" > "$LOGS/$name.out" 2>> "$LOGS/$name.log" &
  pids+=("$!")
  for _ in $(seq 1200); do
    [[ -s "$LOGS/$name.out" ]] && { echo "$name $(head -1 "$LOGS/$name.out")"; return; }
    kill -0 "$!" 2>/dev/null || { echo "$name exited; see $LOGS/$name.log" >&2; exit 1; }
    sleep 0.1
  done
  echo "$name did not start in 2 minutes; see $LOGS/$name.log" >&2; exit 1
}
start sim "$BUILD/server/navchat-sim" --address 127.0.0.1:$SIM_PORT --data "$DATA" \
  --credentials "$LOGS/credentials.json" --hidden-splits val_unseen,test \
  --token-key-file "$LOGS/token-key" --game-token-key-file "$LOGS/game-token-key" --score-ledger "$LOGS/ledger" --audit-log "$LOGS/audit.jsonl"
start navigator "$BUILD/agents/navchat-navigator" --address 127.0.0.1:$NAV_PORT --sim 127.0.0.1:$SIM_PORT \
  --data "$DATA" --policy "$NAV_POLICY" --questioner scripted --credentials "$LOGS/callers.json" \
  $([ "$NAV_POLICY" = teacher ] && echo --oracle-token-file "$LOGS/oracle.token")  # the teacher only
DEADLINE=60
if [ "$GUIDE_POLICY" = human ]; then
  DEADLINE=900  # people answer in minutes
else
  start guide "$BUILD/agents/navchat-guide" --address 127.0.0.1:$GUIDE_PORT --sim 127.0.0.1:$SIM_PORT \
    --data "$DATA" --policy "$GUIDE_POLICY" --token-file "$LOGS/guide.token" --credentials "$LOGS/callers.json"
fi
start coordinator "$BUILD/server/navchat-coordinator" --address 127.0.0.1:$COORD_PORT --sim 127.0.0.1:$SIM_PORT \
  --navigator 127.0.0.1:$NAV_PORT --guide 127.0.0.1:$GUIDE_PORT --navigator-token-file "$LOGS/navigator.token" \
  --guide-name guide --call-deadline-seconds $DEADLINE --credentials "$LOGS/callers.json" \
  --game-token-key-file "$LOGS/game-token-key"
if [ "$GUIDE_POLICY" = human ]; then
  echo "the guide is you: $BUILD/clients/navchat human guide --listen 127.0.0.1:$GUIDE_PORT --sim 127.0.0.1:$SIM_PORT" \
       "--token-file $LOGS/tokens.json --data $DATA --coordinator 127.0.0.1:$COORD_PORT"
fi
echo "evaluate with: $BUILD/clients/navchat eval --coordinator 127.0.0.1:$COORD_PORT --token-file $LOGS/tokens.json"
wait -n  # until one stops (or Ctrl-C)
