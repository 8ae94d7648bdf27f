#!/usr/bin/python3
"""The navigator encoder's work against its floor (issue #28): reads the batcher's usage lines that
navchat-navigator logs when it stops, and navchat-train logs each RMM iteration ("encodings: B batches,
R rows and S LSTM steps a batch, T tokens, X s"), and prints, for each, the histories a batch, the tokens
a second, and the ratio of its seconds to the floor: its tokens times the LSTM's 2 * 4H(E + H)
operations a token at one core's peak GEMM rate (BM_GemmGflops/0 of navchat_bench_agents, measured here
in the same run unless --gflops is given).

  /usr/bin/python3 bench/encoder_floor.py [--bench build/bench/navchat_bench_agents | --gflops G] FILE...
"""
import argparse
import json
import re
import subprocess
import sys

USAGE = re.compile(r"encodings: (\d+) batches, ([\d.]+) rows and ([\d.]+) LSTM steps a batch, (\d+) tokens, ([\d.]+) s")
FLOPS_PER_TOKEN = 2 * 4 * 512 * (256 + 512)  # the paper's encoder: embedding 256, LSTM 512


def peak_gflops(bench):
    out = subprocess.run([bench, "--benchmark_filter=BM_GemmGflops/0$", "--benchmark_format=json",
                          "--benchmark_min_time=0.5"], check=True, capture_output=True, text=True,
                         env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}).stdout
    return json.loads(out)["benchmarks"][0]["GFLOP/s"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bench", default="build/bench/navchat_bench_agents")
    ap.add_argument("--gflops", type=float, help="one core's peak rate (default: measured with --bench)")
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    gflops = a.gflops if a.gflops else peak_gflops(a.bench)
    print("peak GEMM, one core: %.1f GFLOP/s (BM_GemmGflops/0); the encoder's floor: %.2f M operations a token" % (
        gflops, FLOPS_PER_TOKEN / 1e6))
    for path in a.files:
        for line in open(path, errors="replace"):
            m = USAGE.search(line)
            if not m:
                continue
            batches, rows, steps, tokens, seconds = int(m[1]), float(m[2]), float(m[3]), int(m[4]), float(m[5])
            floor = tokens * FLOPS_PER_TOKEN / (gflops * 1e9)
            print("%s: %d batches, %.1f histories a batch, %.0f LSTM steps a batch, %d tokens in %.1f s: "
                  "%.0f tokens/s, floor %.1f s, %.1fx the floor" % (path, batches, rows, steps, tokens, seconds,
                                                                    tokens / seconds if seconds else 0, floor,
                                                                    seconds / floor if floor else 0))


if __name__ == "__main__":
    sys.exit(main())
