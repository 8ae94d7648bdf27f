#!/usr/bin/env python3
"""The table and figures of bench/compare_rmm.sh's runs: compare_rmm_md.py OUT [--human NDH.json ...]

Prints a markdown table (split, model, guide, N, games, GP, SR, SPL, BLEU) and writes OUT/gp_per_question.png
(the paper's Figure 5: GP after each question, one line a model, learned guide, N=1) and
OUT/word_frequency.png (Figure 4: log frequency of the generated words by rank, one line a model, with
the human dialogue's when --human files are given), with each model's vocabulary size in the table."""
import collections
import glob
import json
import math
import os
import sys


def main():
    out = sys.argv[1]
    human = sys.argv[sys.argv.index("--human") + 1:] if "--human" in sys.argv else []
    rows, curves, words = [], {}, {}
    for path in sorted(glob.glob(os.path.join(out, "*", "summary.json"))):
        split, model, guide, n, cond = os.path.basename(os.path.dirname(path)).split("~")
        c = json.load(open(path))["conditions"][0]
        counts = collections.Counter()
        games = os.path.join(os.path.dirname(path), "games.jsonl")
        for line in open(games):
            g = json.loads(line)
            for e in g.get("record", g).get("exchanges", []):
                counts.update((e.get("question", "") + " " + e.get("answer", "")).split())
        rows.append((split, model, guide, n, c["games"], c["goal_progress"], 100 * c.get("success_rate", 0),
                     100 * c.get("spl", 0), 100 * c.get("bleu_questions", 0), 100 * c.get("bleu_answers", 0), len(counts)))
        if guide == "learned" and n == "N1":
            curves[(split, model)] = c.get("gp_per_question", [])
            words[(split, model)] = counts
    # Runs on part of a split (N=3's first games): every model's N=1 GP on those same games, to compare.
    gps = {}
    for path in sorted(glob.glob(os.path.join(out, "*", "games.jsonl"))):
        split, model, guide, n, cond = os.path.basename(os.path.dirname(path)).split("~")
        for line in open(path):
            g = json.loads(line)
            if g.get("ok") and "score" in g.get("record", {}):
                gps.setdefault((split, model, guide, n), {})[g["episode_id"]] = g["record"]["score"].get("goal_progress", 0)
    for (split, model, guide, n), part in sorted(gps.items()):
        if n == "N1":
            continue
        same = [f"{m} N1 {sum(v[e] for e in part) / len(part):.2f}" for (s2, m, g2, n2), v in sorted(gps.items())
                if s2 == split and g2 == guide and n2 == "N1" and all(e in v for e in part)]
        print(f"{split} {guide} guide, the {len(part)} games of {model} {n} ({sum(part.values()) / len(part):.2f} m): "
              + ", ".join(same))
    print()
    print("| split | model | guide | N | games | GP (m) | SR % | SPL % | BLEU Q | BLEU A | vocabulary |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| %s | %s | %s | %s | %d | %.2f | %.1f | %.1f | %.1f | %.1f | %d |" % r)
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
