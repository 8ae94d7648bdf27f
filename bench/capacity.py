"""The capacity plan of docs/deploy.md, from measured costs: starts the four servers on loopback (each with
/metrics), plays an evaluation through the coordinator for each N, and reads for every service the CPU
seconds its process spent (/proc/PID/stat, user + system) and the calls it served (/metrics) per game.
From those: the cores, and the replicas at the Kubernetes requests of deploy/k8s, that 10,000 games an hour
need at 70 % utilisation, and which service is the bottleneck.

  /usr/bin/python3 bench/capacity.py --bin build [--data DIR] [--split S] [--games K] [--branches 1,3]
      [--navigator-policy teacher|learned:CKPT] [--questioner scripted|learned:CKPT] [--guide-policy ...]
      [--out FILE.json]

Without --data it generates a 6-house world. Prints a Markdown table; --out keeps the figures as JSON.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import navchat_py  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
ap.add_argument("--data", help="a data root (default: a generated 6-house world)")
ap.add_argument("--episodes", action="append", default=[], help="SPLIT=FILE for the simulator, repeatable")
ap.add_argument("--split", default="val_seen")
ap.add_argument("--games", type=int, default=16)
ap.add_argument("--branches", default="1,3")
ap.add_argument("--parallel", type=int, default=4)
ap.add_argument("--navigator-policy", default="teacher")
ap.add_argument("--questioner", default="scripted")
ap.add_argument("--guide-policy", default="scripted")
ap.add_argument("--games-per-hour", type=int, default=10000)
ap.add_argument("--out")
args = ap.parse_args()

B = args.bin
NAVCHAT = os.path.join(B, "clients/navchat")
REQUESTS = {"navchat-sim": 0.5, "navchat-navigator": 1.0, "navchat-guide": 0.5, "navchat-coordinator": 0.5}  # deploy/k8s cores
TICK = os.sysconf("SC_CLK_TCK")
T = {"nav": "nav-" + "n" * 20, "guide": "guide-" + "g" * 20, "eval": "eval-" + "e" * 20, "oracle": "orc-" + "o" * 20}
tmp = tempfile.mkdtemp(prefix="navchat_capacity_")
servers = navchat_py.Servers(tmp, env=dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"))
procs = {}


def serve(name, binary, *a):
    procs[name] = servers.start(binary, name, "--address", "127.0.0.1:0", "--metrics-address", "127.0.0.1:0", *a)
    return procs[name][1]


def cpu_seconds(pid):
    with open("/proc/%d/stat" % pid) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime


def calls(info):
    text = urllib.request.urlopen(info["metrics"], timeout=10).read().decode()
    total = 0.0
    for line in text.splitlines():
        if line.startswith("navchat_rpcs_total{"):
            total += float(line.split()[-1])
    return total


def snapshot():
    return {name: (cpu_seconds(p.pid), calls(info)) for name, (p, info) in procs.items()}


try:
    data = args.data
    if not data:
        data = os.path.join(tmp, "world")
        subprocess.run([NAVCHAT, "world", "generate", "--houses", "6", "--seed", "5", "--out", data], check=True,
                       capture_output=True)
    creds = navchat_py.write_credentials(os.path.join(tmp, "creds.json"), T)
    episodes = [x for e in args.episodes for x in ("--episodes", e)]
    sim = serve("navchat-sim", os.path.join(B, "server/navchat-sim"), "--data", data, *episodes, "--credentials", creds)
    nav_extra = ["--oracle-token", T["oracle"]] if args.navigator_policy == "teacher" else []
    nav = serve("navchat-navigator", os.path.join(B, "agents/navchat-navigator"), "--sim", sim["listening"], "--data",
                data, "--policy", args.navigator_policy, "--questioner", args.questioner, "--credentials", creds,
                *nav_extra)
    guide = serve("navchat-guide", os.path.join(B, "agents/navchat-guide"), "--sim", sim["listening"], "--data", data,
                  "--policy", args.guide_policy, "--token", T["guide"], "--credentials", creds)
    coord = serve("navchat-coordinator", os.path.join(B, "server/navchat-coordinator"), "--sim", sim["listening"],
                  "--navigator", nav["listening"], "--guide", guide["listening"], "--navigator-token", T["nav"],
                  "--credentials", creds, "--call-deadline-seconds", "300")
    results = []
    for n in [int(x) for x in args.branches.split(",")]:
        before, start = snapshot(), time.time()
        out = os.path.join(tmp, "eval-N%d" % n)
        r = subprocess.run([NAVCHAT, "eval", "--coordinator", coord["listening"], "--token", T["eval"], "--split",
                            args.split, "--history", "all", "--branches", str(n), "--limit", str(args.games),
                            "--parallel", str(args.parallel), "--out", out, "--quiet"], capture_output=True, text=True)
        wall = time.time() - start
        if r.returncode != 0:
            sys.exit("navchat eval N=%d failed: %s" % (n, r.stderr[-500:]))
        games = json.load(open(os.path.join(out, "summary.json")))["conditions"][0]["games"]
        after = snapshot()
        row = {"branches": n, "games": games, "wall_s": round(wall, 1), "services": {}}
        need = args.games_per_hour / 3600.0
        for name in procs:
            cpu = (after[name][0] - before[name][0]) / games
            rpcs = (after[name][1] - before[name][1]) / games
            cores = cpu * need
            replicas = max(1, math.ceil(cores / (REQUESTS[name] * 0.7)))
            row["services"][name] = {"cpu_s_per_game": round(cpu, 4), "calls_per_game": round(rpcs, 1),
                                     "cores": round(cores, 2), "replicas": replicas}
        row["bottleneck"] = max(row["services"], key=lambda s: row["services"][s]["cores"])
        results.append(row)
finally:
    servers.stop()

print("%d games an hour; navigator %s, questioner %s, guide %s; %s, %s games each\n" %
      (args.games_per_hour, args.navigator_policy, args.questioner, args.guide_policy, args.split, args.games))
print("| N | service | CPU s / game | calls / game | cores for %d games/h | replicas (request, 70 %%) |" % args.games_per_hour)
print("| --- | --- | --- | --- | --- | --- |")
for row in results:
    for name, s in row["services"].items():
        mark = " **(bottleneck)**" if name == row["bottleneck"] else ""
        print("| %d | %s%s | %.3f | %.0f | %.2f | %d × %g core |" % (row["branches"], name, mark, s["cpu_s_per_game"],
                                                              s["calls_per_game"], s["cores"], s["replicas"],
                                                              REQUESTS[name]))
if args.out:
    with open(args.out, "w") as f:
        json.dump({"args": vars(args), "results": results}, f, indent=2)
