#!/usr/bin/env python3
"""What RMM's branch choices did in an evaluation: reads games.jsonl files written by `navchat eval` and
prints, per file and condition, the games, mean GP, how many RMM steps there were, how often the chosen
branch was a sampled action sequence (not the argmax one), how often its actions differ from the argmax
sequence of the same question-answer pair, and the share of forward actions.

Usage: /usr/bin/python3 bench/branch_stats.py DIR/games.jsonl [...]
"""
import collections
import json
import sys


def stats(path):
    by = collections.defaultdict(list)
    with open(path) as f:
        for line in f:
            j = json.loads(line)
            if j.get("ok"):
                by[j["history"]].append(j["record"])
    for history, records in sorted(by.items()):
        steps = sampled = differ = forward = actions = 0
        gp = [r.get("score", {}).get("goal_progress", 0.0) for r in records]
        for r in records:
            for c in r.get("branch_choices", []):
                steps += 1
                chosen = c.get("chosen", 0)
                b = c["branches"][chosen]
                k = b.get("rollout_index", 0)
                sampled += k > 0
                differ += b.get("actions", []) != c["branches"][chosen - k].get("actions", [])
            actions += len(r.get("actions", []))
            forward += sum(a == "ACTION_FORWARD" for a in r.get("actions", []))
        print(json.dumps({"file": path, "history": history, "games": len(records),
                          "goal_progress": round(sum(gp) / max(1, len(gp)), 3), "rmm_steps": steps,
                          "chosen_sampled": sampled, "chosen_actions_differ_from_argmax": differ,
                          "forward_share": round(forward / max(1, actions), 4)}))


if __name__ == "__main__":
    for p in sys.argv[1:]:
        stats(p)
