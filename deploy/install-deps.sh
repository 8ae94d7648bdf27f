#!/usr/bin/env bash
# Installs every Debian 12 package navchat needs to build, test and benchmark. Idempotent.
# `packages` is also what ctest InstallDepsCoversTestPrograms (tests/external_programs_test.py) reads: every
# program the tests, .ci/run, bench/ and deploy/ run must come from one of these or from minbase (Priority:
# required). Keep it one list of package names, comments after #.
set -euo pipefail
packages=(
  build-essential cmake ninja-build ccache pkg-config git ca-certificates binutils
  libabsl-dev libsimdjson-dev nlohmann-json3-dev libcli11-dev libeigen3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libopencv-dev libgoogle-glog-dev libspdlog-dev libcpp-httplib-dev
  libtorch-dev libopenblas0-pthread libgloo-dev
  python3 python3-nltk python3-networkx python3-grpcio python3-protobuf
  chromium tmux nodejs                            # the human players' tests (BrowserHumanWeb: npm below)
  curl procps                                     # MutualTlsTest: curl; LeastPrivilegeTest: pgrep
  python3-yaml docker-compose prometheus openssl  # DeployManifestsTest: compose config, promtool, certificates
  clang-14 libfuzzer-14-dev                       # bench/sanitize.sh, bench/fuzz.sh: ASan + UBSan, libFuzzer
  debootstrap                                     # bench/fresh_root.sh: a bare Debian 12 root
  python3-torch python3-opencv                    # python/: the PyTorch example navigator, python -m navchat eval's plot
)
# kubectl for `kubectl kustomize`: any one already installed will do, else Debian's (1.20).
command -v kubectl > /dev/null || packages+=(kubernetes-client)
# npm for the browser test's playwright-core: any one will do (a Node.js that bundles it, as NodeSource's
# does, conflicts with Debian's npm package), else Debian's.
command -v npm > /dev/null || packages+=(npm)
say() { echo "install-deps: $*" >&2; }

# The play page's browser test drives Chromium with playwright-core (npm; pinned in its package-lock):
# npm ci unless node_modules already holds every locked version; --engine-strict: a Node.js older than a
# package wants fails here, by name, rather than in the test.
browser_tests() {
  local dir
  dir="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/tests/browser"
  node -e 'const d = process.argv[1], lock = require(d + "/package-lock.json");
    for (const [p, e] of Object.entries(lock.packages))
      if (p && require(d + "/" + p + "/package.json").version !== e.version) process.exit(1);' "$dir" 2> /dev/null \
    && return
  (cd "$dir" && npm ci --engine-strict --no-audit --no-fund --loglevel=error) && return
  # Locked packages that want a newer Node.js than this one (engines.node ">=N"), named; else the registry.
  local old
  old=$(node -e 'const lock = require(process.argv[1] + "/package-lock.json"), have = +process.versions.node.split(".")[0];
    for (const [p, e] of Object.entries(lock.packages)) {
      const m = /^>=\s*(\d+)/.exec((e.engines || {}).node || "");
      if (p && m && +m[1] > have) console.log(`${p.replace(/^node_modules\//, "")}@${e.version} wants Node.js ${e.engines.node}`);
    }' "$dir" 2> /dev/null | paste -sd ';' -) || true
  if [ -n "$old" ]; then
    say "npm ci in $dir failed: $old; this Node.js is $(node --version) (Debian 12's nodejs is 18):" \
        "pin versions that run on it in tests/browser/package.json and package-lock.json"
  else
    say "npm ci in $dir failed: the browser test (ctest BrowserHumanWeb) needs its packages" \
        "($(cd "$dir" && node -e 'console.log(Object.keys(require("./package.json").dependencies).join(" "))'))" \
        "from the npm registry (https://registry.npmjs.org): check the network and npm's error above"
  fi
  exit 1
}
installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'; }
missing=()
for p in "${packages[@]}"; do
  installed "$p" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  browser_tests
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo > /dev/null || { say "not root and no sudo: as root, apt-get install ${missing[*]}"; exit 1; }
  SUDO=sudo
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq || { say "apt-get update failed (network, or /etc/apt/sources.list*?); still missing: ${missing[*]}"; exit 1; }
if ! $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"; then
  # Name what apt cannot give: no such package in the configured sources, or not installed after all.
  unknown=()
  for p in "${missing[@]}"; do
    apt-cache policy "$p" 2>/dev/null | grep -q 'Candidate: [^(]' || unknown+=("$p")
  done
  [ ${#unknown[@]} -eq 0 ] || say "no installable candidate in the configured apt sources (Debian 12 main): ${unknown[*]}"
  failed=()
  for p in "${missing[@]}"; do installed "$p" || failed+=("$p"); done
  say "apt-get install failed (see above); not installed: ${failed[*]:-none}"
  exit 1
fi
failed=()
for p in "${missing[@]}"; do installed "$p" || failed+=("$p"); done
[ ${#failed[@]} -eq 0 ] || { say "apt-get install returned 0 but these are still not installed: ${failed[*]}"; exit 1; }
echo "install-deps: installed ${missing[*]}"
# Debian's prometheus package starts its daemon (port 9090) where systemd runs; the tests need only promtool.
if [[ " ${missing[*]} " == *" prometheus "* ]] && [ -d /run/systemd/system ]; then
  $SUDO systemctl disable --now prometheus.service > /dev/null 2>&1 && echo "install-deps: stopped and disabled the prometheus daemon the package started"
fi
browser_tests
