"""Start-up benchmark: navchat vs networkx, in one run.

navchat: bench/navchat_bench_startup loads every connectivity graph, computes all-pairs shortest
distances and paths and the navigable tables. networkx: builds the same graphs (edge when both
viewpoints are included and unobstructed; Euclidean weight) and runs all_pairs_dijkstra_path and
all_pairs_dijkstra_path_length, as the reference code does. Each side runs in a fresh process,
alternating, REPEATS times; medians and their ratio are printed as JSON.

usage: /usr/bin/python3 bench/startup_vs_networkx.py BUILD_DIR DATA_DIR [REPEATS]
"""
import json
import statistics
import subprocess
import sys

NX_CODE = r'''
import glob, json, resource, sys, time
import networkx as nx
t0 = time.perf_counter()
pairs = 0
for f in sorted(glob.glob(sys.argv[1] + "/*_connectivity.json")):
    data = json.load(open(f))
    g = nx.Graph()
    for item in data:
        if not item["included"]:
            continue
        for j, conn in enumerate(item["unobstructed"]):
            if conn and data[j]["included"]:
                p, q = item["pose"], data[j]["pose"]
                w = ((p[3] - q[3]) ** 2 + (p[7] - q[7]) ** 2 + (p[11] - q[11]) ** 2) ** 0.5
                g.add_edge(item["image_id"], data[j]["image_id"], weight=w)
    paths = dict(nx.all_pairs_dijkstra_path(g))
    dists = dict(nx.all_pairs_dijkstra_path_length(g))
    pairs += sum(len(v) for v in dists.values())
seconds = time.perf_counter() - t0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({"seconds": seconds, "peak_rss_mib": rss, "pairs": pairs}))
'''


def main():
    build, data = sys.argv[1], sys.argv[2]
    repeats = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    conn = data + "/matterport/connectivity"
    ours, theirs = [], []
    for _ in range(repeats):
        out = subprocess.run([build + "/bench/navchat_bench_startup", conn], check=True, capture_output=True, text=True)
        ours.append(json.loads(out.stdout))
        out = subprocess.run([sys.executable, "-c", NX_CODE, conn], check=True, capture_output=True, text=True)
        theirs.append(json.loads(out.stdout))
    med = lambda rows, k: statistics.median(r[k] for r in rows)
    print(json.dumps({
        "repeats": repeats,
        "navchat_seconds": round(med(ours, "seconds"), 4),
        "navchat_peak_rss_mib": med(ours, "peak_rss_mib"),
        "networkx_seconds": round(med(theirs, "seconds"), 3),
        "networkx_peak_rss_mib": med(theirs, "peak_rss_mib"),
        "speedup": round(med(theirs, "seconds") / med(ours, "seconds"), 1),
    }))


if __name__ == "__main__":
    main()
