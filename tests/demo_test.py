#!/usr/bin/env python3
"""`navchat demo`, briefly (20 training iterations, 2 games): the story's figures are the games' own.

- the ceiling row is the mean shortest-path distance from each game's start to its goal room, recomputed
  here from the generated world's connectivity files (Dijkstra on unobstructed edges, as CVDN's loader);
- every row's GP is the mean of its games' scores in games.jsonl; the map is a PNG of the game it names;
- each phase is timed; a rerun in the same folder trains and plays nothing again and tells the same story;
- `--data` without the real data's folders fails naming the flag and how to fetch the data.
"""
import argparse
import heapq
import json
import math
import os
import subprocess
import sys
import tempfile


def check(cond, what):
    if not cond:
        print("FAIL", what)
        sys.exit(1)
    print("ok  ", what)


def demo(navchat, out, *extra):
    cmd = [navchat, "demo", "--dir", out, "--train-iterations", "20", "--limit", "2", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if p.returncode != 0:
        print(p.stdout, p.stderr)
    return p


def games(path, history):
    with open(path) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    return [r for r in rows if r["history"] == history and r["ok"]]


def shortest(world, scan, start, goals):
    with open(os.path.join(world, "matterport", "connectivity", scan + "_connectivity.json")) as f:
        nodes = json.load(f)
    pos = {n["image_id"]: (n["pose"][3], n["pose"][7], n["pose"][11]) for n in nodes if n["included"]}
    adj = {i: [] for i in pos}
    for i, n in enumerate(nodes):
        if not n["included"]:
            continue
        for j, ok in enumerate(n["unobstructed"]):
            m = nodes[j]
            if ok and m["included"]:
                adj[n["image_id"]].append((m["image_id"], math.dist(pos[n["image_id"]], pos[m["image_id"]])))
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        if u in goals:
            return d
        for v, w in adj[u]:
            if d + w < dist.get(v, math.inf):
                dist[v] = d + w
                heapq.heappush(heap, (d + w, v))
    return math.inf


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--navchat", required=True)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="navchat_demo_") as tmp:
        out = os.path.join(tmp, "demo")
        p = demo(a.navchat, out)
        check(p.returncode == 0, "navchat demo exits 0")
        with open(os.path.join(out, "story.txt")) as f:
            check(f.read() == p.stdout, "story.txt is what it printed")
        with open(os.path.join(out, "story.json")) as f:
            story = json.load(f)
        labels = [r["label"] for r in story["rows"]]
        check(len(labels) == 5 and "random navigator, QA_{1:i-1}" in labels and
              "learned navigator, QA_{1:i-1}, N=3" in labels, f"five rows: {labels}")
        check(all(r["games"] == 2 for r in story["rows"]), "every row over the 2 games")

        with open(os.path.join(out, "world", "cvdn", "val_unseen.json")) as f:
            episodes = {str(e["idx"]): e for e in json.load(f)}
        learned = games(os.path.join(out, "eval-N1", "games.jsonl"), "all")
        ceilings = []
        for g in learned:
            e = episodes[g["episode_id"]]
            d = shortest(os.path.join(out, "world"), e["scan"], e["start_pano"]["pano"], set(e["end_panos"]))
            check(abs(d - g["record"]["score"]["ceiling"]) < 1e-6, f"game {g['episode_id']}: ceiling {d:.3f} m is the shortest path")
            ceilings.append(d)
        check(abs(story["ceiling"] - sum(ceilings) / len(ceilings)) < 1e-6, f"the ceiling row {story['ceiling']:.2f} m is their mean")
        check(f"ceiling: the shortest path          {story['ceiling']:.2f}" in p.stdout, "and it is printed")

        for label, folder, history in [("learned navigator, QA_{1:i-1}", "eval-N1", "all"),
                                       ("learned navigator, t_O", "eval-N1", "target"),
                                       ("learned navigator, QA_{1:i-1}, N=3", "eval-N3", "all"),
                                       ("random navigator, QA_{1:i-1}", "eval-random", "all")]:
            gs = games(os.path.join(out, folder, "games.jsonl"), history)
            gp = sum(g["record"]["score"].get("goal_progress", 0.0) for g in gs) / len(gs)
            row = next(r for r in story["rows"] if r["label"] == label)
            check(len(gs) == 2 and abs(row["goal_progress"] - gp) < 1e-6, f"{label}: GP {row['goal_progress']:.2f} is its games' mean")
        random_games = games(os.path.join(out, "eval-random", "games.jsonl"), "all")
        check(all(g["record"]["agents"]["navigator"]["policy"] == "random" for g in random_games),
              "the random row is the random navigator's games")

        with open(os.path.join(out, "map.png"), "rb") as f:
            check(f.read(8) == b"\x89PNG\r\n\x1a\n", "map.png is a PNG")
        with open(os.path.join(out, "map.json")) as f:
            drawn = json.loads(f.readline())
        best = max(learned, key=lambda g: (g["record"]["score"].get("success", False), g["record"]["score"].get("goal_progress", 0.0)))
        check(drawn["scan"] == episodes[best["episode_id"]]["scan"] and f"game {best['episode_id']} " in p.stdout,
              f"the map draws game {best['episode_id']}, the best QA_{{1:i-1}} game (a success first)")
        phases = story["phases_seconds"]
        check(set(phases) == {"world", "training", "evaluation", "random baseline", "map"} and
              all(v >= 0 for v in phases.values()) and "Time: world " in p.stdout, f"every phase timed: {phases}")
        with open(os.path.join(out, "nav", "manifest.json")) as f:
            manifest = json.load(f)
        check(manifest["iterations"] == 20, "the navigator trained 20 iterations")
        check(manifest["sizes"]["hidden"] == 256 and manifest["sizes"]["target_cue"] is True and
              "hidden size 256, the target cue," in p.stdout, "at hidden size 256, with the target cue, as the story says")

        lines = {d: sum(1 for _ in open(os.path.join(out, d, "games.jsonl"))) for d in ("eval-N1", "eval-N3", "eval-random")}
        again = demo(a.navchat, out)
        check(again.returncode == 0, "a rerun in the same folder exits 0")
        with open(os.path.join(out, "story.json")) as f:
            story2 = json.load(f)
        check(story2["rows"] == story["rows"], "and tells the same story")
        check(all(sum(1 for _ in open(os.path.join(out, d, "games.jsonl"))) == n for d, n in lines.items()),
              "without playing a game again")
        check(story2["phases_seconds"]["training"] < 30, "or training again")
        other = subprocess.run([a.navchat, "demo", "--dir", out, "--train-iterations", "20", "--limit", "2", "--no-target-cue"],
                               capture_output=True, text=True, timeout=120)
        check(other.returncode != 0 and "with the target cue, from an earlier demo" in other.stderr and "--dir NEW" in other.stderr,
              f"a rerun of another recipe in the folder is refused, saying what to do: {other.stderr.strip()[-200:]}")

        unused = subprocess.run([a.navchat, "demo", "--dir", os.path.join(tmp, "given"), "--navigator", "random", "--hidden", "128",
                                 "--no-target-cue"], capture_output=True, text=True, timeout=60)
        check(unused.returncode != 0 and "--hidden, --target-cue: with --navigator the demo trains no navigator" in unused.stderr,
              f"training flags with --navigator are refused, naming them: {unused.stderr.strip()}")
        bad = subprocess.run([a.navchat, "demo", "--dir", os.path.join(tmp, "bad"), "--data", os.path.join(tmp, "nowhere")],
                             capture_output=True, text=True, timeout=60)
        check(bad.returncode != 0 and "--data" in bad.stderr and "navchat data fetch" in bad.stderr,
              f"--data without the data: {bad.stderr.strip()}")
    print("PASS")


if __name__ == "__main__":
    main()
