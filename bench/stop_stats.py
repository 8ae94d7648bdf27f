#!/usr/bin/env python3
"""Does the navigator act on "you have arrived"? For each games.jsonl of `navchat eval`: the games whose
guide said the navigator was in the goal room (the scripted guide's arrival phrases), how many of those the
navigator then stopped, and how many of all its stops followed such an answer.
  /usr/bin/python3 bench/stop_stats.py EVAL_DIR/games.jsonl ..."""
import json, sys, re
ARRIVED = re.compile(r"you're in the right|you made it|you found it|stop here, the", re.I)
for f in sys.argv[1:]:
    rows = [json.loads(l) for l in open(f) if l.strip()]
    told = told_stopped = stopped = stopped_after = 0
    for r in rows:
        rec = r.get('record', {})
        ex = rec.get('exchanges', [])
        arrived = any(ARRIVED.search(x.get('answer', '')) for x in ex)
        st = rec.get('end_reason') == 'stopped'
        told += arrived; told_stopped += arrived and st; stopped += st; stopped_after += st and arrived
    print(f"{f}: games {len(rows)}, told arrived {told}, of them stopped {told_stopped} ({100*told_stopped/max(told,1):.1f} %); stopped {stopped}, after an arrival answer {stopped_after} ({100*stopped_after/max(stopped,1):.1f} %)")
