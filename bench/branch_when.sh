#!/usr/bin/env bash
# RMM's gain against its compute when it branches only where it pays (issue #28 item 3): on the scripted
# games of a real split (SPLIT, val_unseen), QA_{1:i-1}, the scripted guide, bench/train_real.sh's
# nav-all: N=1, N=3 at every question (the paper), and N=3 only at questions where the navigator's
# entropy over its next action is at least a threshold (`navchat eval --branch-entropy`).
#   bench/branch_when.sh TRAIN_OUT OUT [LIMIT]        (LIMIT: the split's first games; 0: all)
# The thresholds are quantiles of that entropy at the questions of TUNE_SPLIT (val_seen, its first
# TUNE_LIMIT = 40 games, N=3 branching everywhere): QUANTILES (0.5 0.67 0.8) is the share of its
# questions that would not branch. No unseen house chooses them. Each run is bench/eval_real.sh's (its
# folders, wall.json; finished runs are kept). Writes OUT/branch_when.json and OUT/branch_when.png (GP
# against navigator rollouts a game), and prints the table. ARGS: more `navchat eval` flags for the N=3
# runs (e.g. --rule horizon-confidence).
set -euo pipefail
T=$1 OUT=$2 LIMIT=${3:-0}
SPLIT=${SPLIT:-val_unseen} TUNE_SPLIT=${TUNE_SPLIT:-val_seen} TUNE_LIMIT=${TUNE_LIMIT:-40}
QUANTILES=${QUANTILES:-"0.5 0.67 0.8"} ARGS=${ARGS:-}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
export NAVCHAT
mkdir -p "$OUT"
ev() {  # ev DIR SPLIT BRANCHES LIMIT [EVAL_ARGS]
  SPLITS=$2 CONDS=all BRANCHES=$3 N3_GUIDES=scripted GUIDES=scripted TEACHER=0 BLEU=0 EVAL_ARGS="${5:-}" \
    bench/eval_real.sh "$T" "$1" "$4" >&2
}
# A tiny threshold branches at every question and has the engine ask for the entropies.
ev "$OUT/tune" "$TUNE_SPLIT" 3 "$TUNE_LIMIT" "--branch-entropy 1e-9 $ARGS"
read -r -a THRESHOLDS <<< "$(/usr/bin/python3 - "$OUT/tune/$TUNE_SPLIT~scripted~N3~all/games.jsonl" $QUANTILES <<'PY'
import json, sys
h = sorted(e["entropy"] for l in open(sys.argv[1]) for e in json.loads(l)["record"].get("exchanges", []) if "entropy" in e)
print(" ".join("%.4f" % h[min(len(h) - 1, int(float(q) * len(h)))] for q in sys.argv[2:]))
PY
)"
echo "[branch_when] thresholds (nats) from $TUNE_SPLIT at quantiles $QUANTILES: ${THRESHOLDS[*]}" >&2
ev "$OUT/n1" "$SPLIT" 1 "$LIMIT"
ev "$OUT/always" "$SPLIT" 3 "$LIMIT" "$ARGS"
for t in "${THRESHOLDS[@]}"; do ev "$OUT/entropy-$t" "$SPLIT" 3 "$LIMIT" "--branch-entropy $t $ARGS"; done
/usr/bin/python3 - "$OUT" "$SPLIT" "${THRESHOLDS[@]}" <<'PY'
import json, os, sys
out, split, thresholds = sys.argv[1], sys.argv[2], sys.argv[3:]
runs = [("N=1", "n1", 1), ("N=3, every question", "always", 3)] + [("N=3, entropy >= " + t, "entropy-" + t, 3) for t in thresholds]
rows = []
for name, d, n in runs:
    run = os.path.join(out, d, "%s~scripted~N%d~all" % (split, n))
    c = json.load(open(os.path.join(run, "summary.json")))["conditions"][0]
    wall = json.load(open(os.path.join(run, "wall.json")))
    rows.append({"run": name, "games": c["games"], "gp": c["goal_progress"], "success": c["success_rate"],
                 "rollouts": c.get("mean_rollouts", 0), "branched": c.get("branched_rate", 0),
                 "stopped": c["stop_rate"], "wall_s": wall["wall_ms"] / 1000})
json.dump(rows, open(os.path.join(out, "branch_when.json"), "w"), indent=1)
n1, always = rows[0], rows[1]
gain = always["gp"] - n1["gp"]
print("| run | games | GP (m) | of N=3's gain | success % | rollouts a game | of N=3's | questions branched % | wall s |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for r in rows:
    # N=3's gain kept (none to keep when N=3 is not above N=1)
    share = "%.0f %%" % (100 * (r["gp"] - n1["gp"]) / gain) if gain > 0 and r is not n1 else "–"
    print("| %s | %d | %.2f | %s | %.1f | %.1f | %.0f %% | %.0f | %.0f |" % (
        r["run"], r["games"], r["gp"], share, 100 * r["success"], r["rollouts"], 100 * r["rollouts"] / always["rollouts"],
        100 * r["branched"], r["wall_s"]))
points = sorted((r["rollouts"], r["gp"]) for r in rows[1:])
series = {"N=3, entropy thresholds": {"x": [x for x, _ in points], "y": [y for _, y in points]},
          "N=1": {"x": [n1["rollouts"]], "y": [n1["gp"]]}}
json.dump(series, open(os.path.join(out, "branch_when_series.json"), "w"))
PY
"$NAVCHAT" plot --series "$OUT/branch_when_series.json" --title "goal progress (m) against rollouts a game, $SPLIT" \
  --xlabel "navigator rollouts a game" --out "$OUT/branch_when.png" >&2
