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
    try:
        import cv2  # noqa: F401  (Debian's python3-opencv, when present)
    except ImportError:
        print("(no python3-opencv: figures skipped)", file=sys.stderr)
        return
    plot(os.path.join(out, "gp_per_question.png"), "goal progress (m) after each question, learned guide, N=1",
         {f"{m} ({s})": v for (s, m), v in curves.items()}, "question")
    plot(os.path.join(out, "word_frequency.png"), "log10 frequency of generated words by rank",
         {f"{m} ({s})": [math.log10(c) for _, c in cnt.most_common(200)] for (s, m), cnt in words.items()}, "rank")


def plot(path, title, series, xlabel):
    import cv2
    import numpy as np
    W, H, left, right, top, bottom = 760, 440, 60, 190, 40, 50
    img = np.full((H, W, 3), 255, np.uint8)
    vals = [v for s in series.values() for v in s]
    if not vals:
        return
    lo, hi = min(0.0, min(vals)), max(vals) * 1.05 or 1.0
    xmax = max(len(s) for s in series.values())
    X = lambda k: int(left + (W - left - right) * (k / max(1, xmax - 1)))
    Y = lambda v: int(H - bottom - (H - top - bottom) * (v - lo) / (hi - lo))
    cv2.line(img, (left, Y(lo)), (left, Y(hi)), (0, 0, 0))
    cv2.line(img, (left, Y(lo)), (W - right, Y(lo)), (0, 0, 0))
    for k in range(5):
        v = lo + (hi - lo) * k / 4
        cv2.putText(img, f"{v:.1f}", (8, Y(v) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0))
    cv2.putText(img, title, (left, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0))
    cv2.putText(img, xlabel, (W // 2 - 60, H - 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0))
    colours = [(200, 80, 30), (40, 160, 40), (30, 30, 200), (140, 0, 140), (0, 140, 140), (90, 90, 90)]
    for i, (name, s) in enumerate(series.items()):
        c = colours[i % len(colours)]
        for k in range(1, len(s)):
            cv2.line(img, (X(k - 1), Y(s[k - 1])), (X(k), Y(s[k])), c, 2, cv2.LINE_AA)
        cv2.putText(img, name, (W - right + 10, top + 20 + 20 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv2.LINE_AA)
    cv2.imwrite(path, img)


if __name__ == "__main__":
    main()
