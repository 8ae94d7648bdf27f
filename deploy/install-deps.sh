#!/usr/bin/env bash
# Installs every Debian 12 package navchat needs to build, test and benchmark. Idempotent.
set -euo pipefail
packages=(
  build-essential cmake ninja-build ccache pkg-config git
  libabsl-dev libsimdjson-dev nlohmann-json3-dev libcli11-dev libeigen3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libopencv-dev libgoogle-glog-dev libspdlog-dev libcpp-httplib-dev
  libtorch-dev libopenblas0-pthread libgloo-dev
  python3-nltk python3-networkx python3-grpcio python3-protobuf
  chromium tmux nodejs
  python3-yaml docker-compose prometheus openssl  # DeployManifestsTest: compose config, promtool, certificates
  clang-14 libfuzzer-14-dev                       # bench/sanitize.sh, bench/fuzz.sh: ASan + UBSan, libFuzzer
)
# kubectl for `kubectl kustomize`: any one already installed will do, else Debian's (1.20).
command -v kubectl > /dev/null || packages+=(kubernetes-client)
# The play page's browser test drives Chromium with playwright-core (npm; pinned in its package-lock).
browser_tests() {
  local dir
  dir="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/tests/browser"
  [ -d "$dir/node_modules/playwright-core" ] || (cd "$dir" && npm ci --no-audit --no-fund --loglevel=error)
}
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  browser_tests
  exit 0
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO=sudo
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
# Debian's prometheus package starts its daemon (port 9090) where systemd runs; the tests need only promtool.
if [[ " ${missing[*]} " == *" prometheus "* ]] && [ -d /run/systemd/system ]; then
  $SUDO systemctl disable --now prometheus.service > /dev/null 2>&1 && echo "install-deps: stopped and disabled the prometheus daemon the package started"
fi
browser_tests
