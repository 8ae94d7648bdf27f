#!/usr/bin/env bash
# How long to fine-tune the speaker on human dialogue, chosen without the held-out games:
#   bench/speaker_finetune_select.sh TRAIN_OUT OUT ["200 400 600 800 1200"]
# TRAIN_OUT is bench/train_real.sh's folder (its real3 games, its ckpt/speaker-scripted). The human NDH
# training games (real3/ndh/val_seen_train.json) are split again by game: game_idx % 5 == 1 validate
# (OUT/ft_val.json), the rest fine-tune (OUT/ft_train.json) from speaker-scripted, one resumed run that
# stops at each count; OUT/bleu.jsonl gets the BLEU of its questions and answers on the validation games
# at each. The held-out games (val_seen_heldout.json) are not read. Resumable: counts done are skipped.
set -euo pipefail
T=$1 OUT=$2 COUNTS=${3:-"200 400 600 800 1200"}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
G=$T/real3
mkdir -p "$OUT"
start=$(date +%s)
if [[ ! -f $OUT/ft_val.json ]]; then
  /usr/bin/python3 - "$G/ndh/val_seen_train.json" "$OUT" <<'PY'
import json, os, sys
games = json.load(open(sys.argv[1]))
parts = {"ft_train": [g for g in games if g["game_idx"] % 5 != 1], "ft_val": [g for g in games if g["game_idx"] % 5 == 1]}
for name, part in parts.items():
    tmp = os.path.join(sys.argv[2], f".{name}.json.tmp")
    json.dump(part, open(tmp, "w"))
    os.replace(tmp, os.path.join(sys.argv[2], f"{name}.json"))
    print(f"[finetune_select] {name}: {len(part)} instances of {len({g['game_idx'] for g in part})} games", file=sys.stderr)
PY
fi
for n in $COUNTS; do
  if grep -q "\"iterations\":$n," "$OUT/bleu.jsonl" 2>/dev/null; then continue; fi
  "$NAVCHAT" train speaker --data "$G" --episodes "$OUT/ft_train.json" --init "$T/ckpt/speaker-scripted" \
    --iterations "$n" --out "$OUT/ft" --resume > "$OUT/train-$n.log"
  bleu=$("$NAVCHAT" train bleu --data "$G" --speaker "$OUT/ft" --episodes "$OUT/ft_val.json")
  echo "{\"iterations\":$n,${bleu#\{}" | tee -a "$OUT/bleu.jsonl"
done
echo "[finetune_select] done in $(( $(date +%s) - start )) s; validation BLEU in $OUT/bleu.jsonl" >&2
