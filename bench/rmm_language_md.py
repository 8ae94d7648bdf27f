#!/usr/bin/env python3
"""The speaker's language through RMM runs: rmm_language_md.py RUN [RUN ...]

Each RUN is a `navchat train rmm` output folder (bench/train_rmm.sh's OUT/rmm-*): reads RUN/progress.jsonl
and prints one markdown row per run with the validation figures at iteration 0 (the pretrained pair) and
at the run's last validation — GP, the vocabulary and distinct answers a game of the validation games' own
dialogue, answer BLEU and first-direction accuracy at the scripted games' identical states, answer BLEU
against the held-out human games — then, for runs named alike but for a seed (-sN), their mean and
range. Also the mean seconds an iteration spent learning (the anchor's cost)."""
import collections
import json
import os
import re
import sys

FIGURES = [("val_gp", "GP (m)", "%.1f"), ("val_vocabulary", "words", "%d"),
           ("val_distinct_answers_a_game", "distinct A/game %", "%.0f", 100),
           ("val_bleu_answers", "BLEU A same states", "%.1f"), ("val_direction_accuracy", "direction %", "%.0f", 100),
           ("val_human_bleu_answers", "BLEU A human", "%.2f")]


def validations(run):
    lines = [json.loads(l) for l in open(os.path.join(run, "progress.jsonl")) if l.strip()]
    vals = [l for l in lines if "val_gp" in l]
    learn = [l["learn_s"] for l in lines if "learn_s" in l]
    return vals[0], vals[-1], sum(learn) / max(1, len(learn))


def cell(fig, v):
    scale = fig[3] if len(fig) > 3 else 1
    return fig[2] % (scale * v[fig[0]]) if fig[0] in v else "-"


def main():
    runs = sys.argv[1:]
    if not runs:
        sys.exit(__doc__)
    head = ["run", "iteration"] + [f[1] for f in FIGURES] + ["learn s/it"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    groups = collections.OrderedDict()
    first = None
    for run in runs:
        start, last, learn = validations(run)
        name = os.path.basename(os.path.normpath(run))
        if first is None:
            first = start
            print("| pretrained | 0 | " + " | ".join(cell(f, start) for f in FIGURES) + " | - |")
        print("| %s | %d | " % (name, last["iteration"]) + " | ".join(cell(f, last) for f in FIGURES) + " | %.1f |" % learn)
        groups.setdefault(re.sub(r"-s\d+", "", name), []).append(last)
    for name, lasts in groups.items():
        if len(lasts) < 2:
            continue
        row = []
        for f in FIGURES:
            xs = [(f[3] if len(f) > 3 else 1) * v[f[0]] for v in lasts if f[0] in v]
            row.append((f[2] + " (" + f[2] + "–" + f[2] + ")") % (sum(xs) / len(xs), min(xs), max(xs)) if xs else "-")
        print("| **%s**, mean of %d seeds (range) | | " % (name, len(lasts)) + " | ".join(row) + " | |")


if __name__ == "__main__":
    main()
