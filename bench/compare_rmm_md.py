#!/usr/bin/env python3
"""The table and figures of bench/compare_rmm.sh's runs: compare_rmm_md.py OUT [OUT ...] [--human NDH.json ...]

Prints a markdown table (split, condition, model, guide, N, games, GP, SR, SPL, BLEU) of the runs in
every OUT (a run found in several: the first OUT's) and writes into the first OUT gp_per_question.png
(the paper's Figure 5: GP after each question, one line a model and split, QA_{1:i-1}, learned guide,
N=1) and word_frequency.png (Figure 4: log frequency of the generated words by rank, the same runs,
with the human dialogue's when --human files are given), with each run's vocabulary size in the table."""
import collections
import glob
import json
import math
import os
import sys


CONDITIONS = {"target": "t_O", "last-qa": "QA_{i-1}", "all": "QA_{1:i-1}"}


def runs(outs, name):
    """Each run's `name` file (summary.json, games.jsonl), the first OUT's where several hold the run."""
    found = {}
    for out in outs:
        for path in glob.glob(os.path.join(out, "*", name)):
            found.setdefault(os.path.basename(os.path.dirname(path)), path)
    order = {c: k for k, c in enumerate(CONDITIONS)}
    return [found[r] for r in sorted(found, key=lambda r: (r.split("~")[0], order.get(r.split("~")[4], 9), r))]


def main():
    args = sys.argv[1:]
    human = args[args.index("--human") + 1:] if "--human" in args else []
    outs = args[:args.index("--human")] if "--human" in args else args
    out = outs[0]
    rows, curves, words = [], {}, {}
    for path in runs(outs, "summary.json"):
        split, model, guide, n, cond = os.path.basename(os.path.dirname(path)).split("~")
        c = json.load(open(path))["conditions"][0]
        counts = collections.Counter()
        games = os.path.join(os.path.dirname(path), "games.jsonl")
        for line in open(games):
            g = json.loads(line)
            for e in g.get("record", g).get("exchanges", []):
                counts.update((e.get("question", "") + " " + e.get("answer", "")).split())
        rows.append((split, CONDITIONS.get(cond, cond), model, guide, n, c["games"], c["goal_progress"], 100 * c.get("success_rate", 0),
                     100 * c.get("spl", 0), 100 * c.get("bleu_questions", 0), 100 * c.get("bleu_answers", 0), len(counts)))
        if guide == "learned" and n == "N1" and cond == "all":
            curves[(split, model)] = c.get("gp_per_question", [])
            words[(split, model)] = counts
    # Runs on part of a split (N=3's first games): every model's N=1 GP on those same games, to compare.
    gps = {}
    for path in runs(outs, "games.jsonl"):
        split, model, guide, n, cond = os.path.basename(os.path.dirname(path)).split("~")
        for line in open(path):
            g = json.loads(line)
            if g.get("ok") and "score" in g.get("record", {}):
                gps.setdefault((split, cond, model, guide, n), {})[g["episode_id"]] = g["record"]["score"].get("goal_progress", 0)
    for (split, cond, model, guide, n), part in sorted(gps.items()):
        if n == "N1":
            continue
        same = [f"{m} N1 {sum(v[e] for e in part) / len(part):.2f}" for (s2, c2, m, g2, n2), v in sorted(gps.items())
                if s2 == split and c2 == cond and g2 == guide and n2 == "N1" and all(e in v for e in part)]
        print(f"{split} {CONDITIONS.get(cond, cond)} {guide} guide, the {len(part)} games of {model} {n} "
              f"({sum(part.values()) / len(part):.2f} m): " + ", ".join(same))
    print()
    print("| split | condition | model | guide | N | games | GP (m) | SR % | SPL % | BLEU Q | BLEU A | vocabulary |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| %s | %s | %s | %s | %s | %d | %.2f | %.1f | %.1f | %.1f | %.1f | %d |" % r)
    if human:
        counts = collections.Counter()
        for f in human:
            for inst in json.load(open(f)):
                for t in inst.get("dialog_history", []):
                    counts.update(t.get("message", "").lower().split())
        words[("human", "human")] = counts
        print(f"\nhuman dialogue ({', '.join(human)}): vocabulary {len(counts)}")
    navchat = os.environ.get("NAVCHAT", "build/clients/navchat")
    plot(navchat, os.path.join(out, "gp_per_question.png"), "goal progress (m) after each question, learned guide, N=1",
         "question", {f"{m} ({s})": v for (s, m), v in curves.items()})
    plot(navchat, os.path.join(out, "word_frequency.png"), "log10 frequency of the generated words by rank", "rank",
         {f"{m} ({s})": [math.log10(c) for _, c in cnt.most_common(200)] for (s, m), cnt in words.items()})


def plot(navchat, path, title, xlabel, series):
    """Draws through `navchat plot` (OpenCV in C++; Debian's python3 has no cv2 here)."""
    import subprocess
    spec = path + ".json"
    with open(spec, "w") as f:
        json.dump(series, f)
    subprocess.run([navchat, "plot", "--series", spec, "--title", title, "--xlabel", xlabel, "--out", path],
                   check=True, stdout=subprocess.DEVNULL)


if __name__ == "__main__":
    main()
