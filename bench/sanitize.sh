#!/usr/bin/env bash
# The simulator, rpc and simulator-server unit tests under AddressSanitizer + UndefinedBehaviorSanitizer,
# and the libFuzzer targets (tests/fuzz), in one clang-14 build folder, SAN_BUILD (build-san):
#   bench/sanitize.sh configure|tests|fuzz-targets
set -euo pipefail
B=${SAN_BUILD:-build-san}
flags="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
case ${1:-tests} in
  configure)
    mkdir -p "$B"
    [[ -f $B/CMakeCache.txt ]] || CC=clang-14 CXX=clang++-14 cmake -S . -B "$B" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
      -DNAVCHAT_FUZZ=ON -DCMAKE_CXX_FLAGS="$flags -fsanitize=fuzzer-no-link" -DCMAKE_C_FLAGS="$flags" \
      -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" > "$B/configure.log" 2>&1 \
      || { cat "$B/configure.log"; exit 1; } ;;
  tests)
    "$0" configure
    cmake --build "$B" --target simulator_test rpc_test sim_server_test sim_server_session_test
    export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
    for t in simulator/simulator_test rpc/rpc_test tests/sim_server_test tests/sim_server_session_test; do
      echo "sanitize: $t"
      "$B/$t" --gtest_brief=1
    done ;;
  fuzz-targets)
    "$0" configure
    cmake --build "$B" --target fuzz_all ;;
  *) echo "usage: $0 configure|tests|fuzz-targets" >&2; exit 2 ;;
esac
