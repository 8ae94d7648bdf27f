"""Markdown of the evaluation table from bench/eval_table.sh's folders: one row per data, guide and N, the
goal progress per condition, then oracle GP, BLEU, success and SPL of the QA_{1:i-1} ("all") run.
    python3 bench/eval_table_md.py OUT"""
import glob
import json
import os
import sys

out = sys.argv[1]
rows = {}
for path in sorted(glob.glob(os.path.join(out, "*", "summary.json"))):
    data, guide, n, cond = os.path.basename(os.path.dirname(path)).split("-", 3)
    s = json.load(open(path))
    rows.setdefault((data, guide, n), {})[cond] = s["conditions"][0]


def gp_over(folder, ids):
    """Mean GP of the QA_{1:i-1} games of `folder` over episodes `ids`."""
    gps = []
    for line in open(os.path.join(out, folder, "games.jsonl")):
        j = json.loads(line)
        if j["ok"] and j["history"] == "all" and j["episode_id"] in ids and "score" in j["record"]:
            gps.append(j["record"]["score"].get("goal_progress", 0.0))
    return sum(gps) / len(gps) if gps else None


def episodes(folder):
    return {json.loads(line)["episode_id"] for line in open(os.path.join(out, folder, "games.jsonl"))}


def f(x, scale=1):
    return "–" if x is None else "%.2f" % (scale * x)


print("| data | guide | N | games | GP t_O | GP QA_{i-1} | GP QA_{1:i-1} | oracle GP | BLEU Q | BLEU A | success % | SPL % |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for (data, guide, n), conds in sorted(rows.items(), key=lambda kv: (kv[0][0] != "generated", kv[0][2], kv[0][1] != "scripted")):
    a = conds.get("all")
    gp = {c: f(conds[c]["goal_progress"]) if c in conds else "–" for c in ("target", "last-qa", "all")}
    games = "/".join(str(conds[c]["scored"]) for c in ("target", "last-qa", "all") if c in conds)
    print("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
        "generated val_unseen" if data == "generated" else "real val_seen", guide, n[1:], games, gp["target"],
        gp["last-qa"], gp["all"], f(a and a["oracle_goal_progress"]), f(a and a["bleu_questions"], 100),
        f(a and a["bleu_answers"], 100), f(a and a["success_rate"], 100), f(a and a["spl"], 100)))

print()
for (data, guide, n), conds in sorted(rows.items()):
    n3 = "%s-%s-N3-all" % (data, guide)
    if n == "N1" and "all" in conds and os.path.exists(os.path.join(out, n3)):
        ids = episodes(n3)
        print("- %s, %s guide: on the %d episodes of the N=3 row, GP QA_{1:i-1} is %s with N=1 and %s with N=3." % (
            "generated val_unseen" if data == "generated" else "real val_seen", guide, len(ids),
            f(gp_over("%s-%s-N1-all" % (data, guide), ids)), f(gp_over(n3, ids))))
