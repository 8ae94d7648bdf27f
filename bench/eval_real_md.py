"""Markdown of the real-house results from bench/eval_real.sh's folder, in the paper's Table 2 layout: per
split, one row per guide and N, goal progress of the three per-condition navigators (each under its own
condition), then the QA_{1:i-1} navigator's oracle GP, success, SPL and BLEU against the games' scripted
dialogue; the shortest-path teacher's GP (the ceiling) last. Then the speakers' BLEU against people.
    /usr/bin/python3 bench/eval_real_md.py OUT"""
import glob
import json
import os
import sys

out = sys.argv[1]
runs = {}
for path in sorted(glob.glob(os.path.join(out, "*", "summary.json"))):
    split, guide, n, cond = os.path.basename(os.path.dirname(path)).split("~")
    s = json.load(open(path))
    c = s["conditions"][0]
    wall = os.path.join(os.path.dirname(path), "wall.json")
    w = json.load(open(wall)) if os.path.exists(wall) else {}
    c["wall_s"] = w["wall_ms"] / 1000 if w else None
    c["played"] = w.get("played", c["scored"])  # games played by the timed run (a resumed one plays the rest)
    runs[(split, guide, n, cond)] = c


def f(x, scale=1):
    return "–" if x is None else "%.1f" % (scale * x)


GUIDE = {"scripted": "scripted", "speaker-scripted": "learned (scripted games)",
         "speaker": "learned (+ human fine-tune)"}
print("| split | guide | N | games | GP t_O | GP QA_{i-1} | GP QA_{1:i-1} | oracle GP | success % | SPL % "
      "| BLEU Q | BLEU A |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for split in ("val_seen", "val_unseen"):
    keys = sorted({(g, n) for (s, g, n, c) in runs if s == split and c != "teacher"},
                  key=lambda k: (k[1], list(GUIDE).index(k[0]) if k[0] in GUIDE else 9))
    for guide, n in keys:
        conds = {c: runs.get((split, guide, n, c)) for c in ("target", "last-qa", "all")}
        a = conds["all"]
        games = "/".join(str(v["scored"]) for v in conds.values() if v)
        print("| real %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
            split, GUIDE.get(guide, guide), n[1:], games,
            *(f(v and v["goal_progress"]) for v in conds.values()), f(a and a["oracle_goal_progress"]),
            f(a and a["success_rate"], 100), f(a and a["spl"], 100), f(a and a["bleu_questions"], 100),
            f(a and a["bleu_answers"], 100)))
    t = runs.get((split, "scripted", "N1", "teacher"))
    if t:
        print("| real %s | shortest path (the ceiling) | – | %d | %s | %s | %s | %s | %s | %s | – | – |" % (
            split, t["scored"], *(f(t["goal_progress"]),) * 4, f(t["success_rate"], 100), f(t["spl"], 100)))

print()
print("| speaker | BLEU Q, human held-out | BLEU A, human held-out | pairs |")
print("| --- | --- | --- | --- |")
for path in sorted(glob.glob(os.path.join(out, "bleu~*.json"))):
    b = json.load(open(path))
    name = os.path.basename(path)[len("bleu~"):-len(".json")]
    print("| %s | %.1f | %.1f | %d |" % (GUIDE.get(name, name), b["bleu_questions"], b["bleu_answers"], b["answers"]))

print()
print("| run | games | wall s | games/min |")
print("| --- | --- | --- | --- |")
for (split, guide, n, cond), c in sorted(runs.items()):
    if c["wall_s"]:
        print("| %s %s %s %s | %d | %.0f | %.1f |" % (split, guide, n, cond, c["played"], c["wall_s"],
                                               60 * c["played"] / c["wall_s"]))
