"""The Python navigator's games a minute against the C++ navigator's, the same rule, side by side.

`navchat up` serves a generated world with the C++ `forward` navigator; python/examples/forward_navigator.py
serves the same rule from Python, behind a second navchat-coordinator that shares up's simulator and
guide. `navchat eval` (the same C++ client for both) plays GAMES games of the train split through each
coordinator, alternating ROUNDS times; the figure is the ratio of games a minute, Python over C++,
per round and in all (the goal of issue 32: >= 0.5).

usage: /usr/bin/python3 bench/python_navigator.py [--bin build] [--games 100] [--rounds 3] [--parallel 4]
"""
import argparse
import json
import os
import re
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import python_pkg_fixture as fx  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--bin", default="build")
ap.add_argument("--games", type=int, default=100)
ap.add_argument("--rounds", type=int, default=3)
ap.add_argument("--parallel", type=int, default=4)
a = ap.parse_args()
tmp = fx.tmpdir("navchat_bench_pynav_")
NAVCHAT = fx.binary(a.bin, "navchat")
world = fx.generate_world(NAVCHAT, os.path.join(tmp, "world"), houses=20, seed=1)
logs = os.path.join(tmp, "logs")
servers = fx.Servers(tmp)
try:
    _, up = servers.start("up", [NAVCHAT, "up", "--data", world, "--navigator-policy", "forward", "--log-dir", logs])
    creds = os.path.join(logs, "callers.json")  # navchat up's callers file for its agents (or, before it had one, credentials.json)
    if not os.path.exists(creds):
        creds = os.path.join(logs, "credentials.json")
    _, nav = servers.start("py-navigator", [sys.executable, os.path.join(fx.ROOT, "python", "examples", "forward_navigator.py"),
                                            "--sim", up["simulator"], "--credentials", creds],
                           env=fx.python_env(a.bin))
    _, co = servers.start("coordinator", [fx.binary(a.bin, "navchat-coordinator"), "--address", "127.0.0.1:0", "--sim",
                                          up["simulator"], "--navigator", nav["listening"], "--guide", up["guide"],
                                          "--navigator-token-file", os.path.join(logs, "navigator.token"), "--guide-name",
                                          "guide", "--credentials", creds])
    rates = {"cpp": [], "python": []}
    for r in range(a.rounds):
        for who, addr in (("cpp", up["coordinator"]), ("python", co["listening"])):
            out = os.path.join(tmp, "%s-%d" % (who, r))
            t = time.time()
            p = subprocess.run([NAVCHAT, "eval", "--coordinator", addr, "--token-file", up["tokens"], "--split", "train",
                                "--limit", str(a.games), "--parallel", str(a.parallel), "--quiet", "--out", out],
                               capture_output=True, text=True)
            if p.returncode != 0:
                sys.exit("navchat eval through the %s navigator failed: %s" % (who, p.stderr[-500:]))
            m = re.search(r"(\d+) games played in ([\d.]+) s \(([\d.]+) games/min\)", p.stdout)
            rates[who].append(float(m.group(3)))
            with open(os.path.join(out, "summary.json")) as f:
                games = json.load(f)["conditions"][0]["games"]
            print(json.dumps({"round": r, "navigator": who, "games": games, "games_per_min": float(m.group(3)),
                              "wall_s": round(time.time() - t, 2)}), flush=True)
    ratio = [p / c for p, c in zip(rates["python"], rates["cpp"])]
    print(json.dumps({"python_over_cpp_games_per_min": [round(x, 3) for x in ratio],
                      "overall": round(sum(rates["python"]) / sum(rates["cpp"]), 3),
                      "cpp_games_per_min": rates["cpp"], "python_games_per_min": rates["python"],
                      "games": a.games, "parallel": a.parallel}))
finally:
    servers.stop()
