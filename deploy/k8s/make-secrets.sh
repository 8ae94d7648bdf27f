#!/usr/bin/env bash
# Makes real secret material for compose and Kubernetes in OUT (outside the repository; never commit it):
# a CA, one certificate per server (also its client certificate towards its upstreams) and one for
# `navchat eval`, the simulator's token key and credentials (token hashes), the game-token key (the
# simulator's and the coordinator's), the callers file (hashes), each process's token file, tokens.json
# (all tokens: for people, never mounted), and
# OUT/kustomization.yaml: an overlay of deploy/k8s whose Secrets hold these files instead of placeholders.
#   deploy/k8s/make-secrets.sh OUT [NAMESPACE]      (NAMESPACE: navchat, as deploy/k8s sets it)
#   NAVCHAT_SECRETS=OUT docker-compose -f deploy/compose.yaml up
#   kubectl apply -k OUT
# Existing files in OUT are kept (delete one to remake it), so running it again renews nothing by surprise.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 OUT [NAMESPACE]" >&2; exit 2; }
OUT=$1 NS=${2:-navchat} DAYS=${DAYS:-365}
K8S=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
mkdir -p "$OUT" && chmod 700 "$OUT"  # the folder guards the files; they are 0644 so containers' uid 10001 reads compose's bind mounts
OUT=$(cd "$OUT" && pwd)
cd "$OUT"
umask 022

token() { head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n'; }
sha256() { printf '%s' "$1" | sha256sum | cut -d' ' -f1; }
[ -s token-key ] || token > token-key  # 64 bytes of hex: the HMAC key of session tokens, shared by every simulator replica
# The key of the coordinator's per-game navigator tokens: the simulators verify them with it. Never the
# token key: a coordinator holding that could sign session states and run ids.
[ -s game-token-key ] || token > game-token-key
if [ -s credentials.json ] && grep -q '"token":' credentials.json; then
  echo "make-secrets: $OUT/credentials.json holds tokens in clear (made by an older make-secrets.sh); delete" \
       "credentials.json and callers.json to remake them with token hashes (docs/security.md)" >&2
  exit 1
fi
if [ ! -s credentials.json ]; then
  NAV=$(token) GUIDE=$(token) EVAL=$(token) ORACLE=$(token) ADMIN=$(token)
  printf '%s\n' "$NAV" > navigator.token; printf '%s\n' "$GUIDE" > guide.token
  printf '%s\n' "$EVAL" > evaluator.token; printf '%s\n' "$ORACLE" > oracle.token
  # The roles of deploy/up.sh: the coordinator owns the games' sessions (navigator), the guide is trusted,
  # the oracle credential (guide, oracle) is for the teacher navigator only; the admin one stays here.
  # Least privilege: the simulator checks tokens against their SHA-256 and holds none of them.
  cat > credentials.json <<JSON
{"credentials": [
  {"name": "coordinator", "role": "navigator", "token_sha256": "$(sha256 "$NAV")"},
  {"name": "guide", "role": "guide", "token_sha256": "$(sha256 "$GUIDE")", "trusted": true},
  {"name": "eval", "role": "evaluator", "token_sha256": "$(sha256 "$EVAL")"},
  {"name": "oracle", "role": "guide", "token_sha256": "$(sha256 "$ORACLE")", "oracle": true},
  {"name": "admin", "role": "admin", "token_sha256": "$(sha256 "$ADMIN")"}]}
JSON
  printf '{"navigator": "%s", "guide": "%s", "evaluator": "%s", "admin": "%s"}\n' "$NAV" "$GUIDE" "$EVAL" "$ADMIN" > tokens.json
fi
# What the agents and the coordinator check their callers against: the same hashes, without the admin entry.
[ -s callers.json ] || grep -v '"admin"' credentials.json | sed '$ s/,$/]}/' > callers.json

# The CA (ca.key never leaves OUT) and its certificates: EC P-256, names for compose and for the namespace.
ec=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)
[ -s ca.crt ] || openssl req -x509 "${ec[@]}" -keyout ca.key -out ca.crt -days "$DAYS" -subj "/CN=navchat CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
chmod 600 ca.key
# cert NAME COMPOSE_NAME K8S_SERVICE: NAME.crt/.key for server and client use.
cert() {
  local name=$1 compose=$2 svc=$3 san
  [ -s "$name.crt" ] && return
  san="DNS:$compose,DNS:$svc,DNS:$svc.$NS,DNS:$svc.$NS.svc,DNS:$svc.$NS.svc.cluster.local,DNS:localhost,IP:127.0.0.1"
  openssl req -new "${ec[@]}" -keyout "$name.key" -out "$name.csr" -subj "/CN=$svc" 2>/dev/null
  openssl x509 -req -in "$name.csr" -CA ca.crt -CAkey ca.key -CAcreateserial -days "$DAYS" -out "$name.crt" \
    -extfile <(printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\nkeyUsage=critical,digitalSignature\nbasicConstraints=CA:FALSE\n' "$san") 2>/dev/null
  rm -f "$name.csr"
  chmod 644 "$name.key"  # compose bind-mounts it as is, and the containers run as uid 10001; OUT is 0700
}
cert sim sim navchat-sim
cert navigator navigator navchat-navigator
cert guide guide navchat-guide
cert coordinator coordinator navchat-coordinator
cert eval eval navchat-eval  # a client only: navchat eval (and the merge, which needs none)

# The overlay: deploy/k8s with these files in its Secrets (same names: the Jobs' kustomizations refer to them).
REL=$(realpath --relative-to="$OUT" "$K8S")
{
  echo "# Made by deploy/k8s/make-secrets.sh: deploy/k8s with real secrets. kubectl apply -k $OUT"
  echo "# (bases: rather than resources: so that old kubectl releases render it too.)"
  echo "namespace: $NS"
  echo "bases:"
  echo "- $REL"
  echo "generatorOptions:"
  echo "  disableNameSuffixHash: true"
  echo "secretGenerator:"
  secret() {
    echo "- name: $1"
    echo "  behavior: replace"
    echo "  files:"
    shift
    for f in "$@"; do echo "  - $f"; done
  }
  secret navchat-sim credentials.json token-key game-token-key tls.crt=sim.crt tls.key=sim.key ca.crt
  secret navchat-navigator callers.json oracle.token tls.crt=navigator.crt tls.key=navigator.key ca.crt
  secret navchat-guide callers.json guide.token tls.crt=guide.crt tls.key=guide.key ca.crt
  secret navchat-coordinator callers.json navigator.token game-token-key tls.crt=coordinator.crt tls.key=coordinator.key ca.crt
  secret navchat-eval evaluator.token tls.crt=eval.crt tls.key=eval.key ca.crt
} > kustomization.yaml
echo "make-secrets: $OUT (kubectl apply -k $OUT; NAVCHAT_SECRETS=$OUT docker-compose -f deploy/compose.yaml up)"
