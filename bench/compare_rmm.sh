#!/usr/bin/env bash
# The paper's comparison on the real houses (docs/evaluation.md#rmm-training-and-the-data-augmentation-baseline): each MODEL — a navigator
# checkpoint and the speaker that asks and answers for it — played on a real split's scripted games,
# one `navchat up` stack and one `navchat eval` each, into OUT/<split>~<model>~<guide>~N<n>~<condition>/:
#   bench/compare_rmm.sh TRAIN_OUT OUT NAME=NAVIGATOR:SPEAKER ...
# e.g. seq2seq=$T/ckpt/nav-all:$T/ckpt/speaker da=OUT/da:$T/ckpt/speaker rmm=OUT/rmm:OUT/rmm/speaker.
# GUIDES: "learned" (the model's speaker) and/or "scripted"; BRANCHES "1 3" (N=3 for the models in
# N3_MODELS, the first N3_LIMIT games); SPLITS (val_unseen); CONDITION (all). Finished runs are kept.
# Then: /usr/bin/python3 bench/compare_rmm_md.py OUT
set -euo pipefail
T=$1 OUT=$2
shift 2
SPLITS=${SPLITS:-val_unseen} GUIDES=${GUIDES:-learned} BRANCHES=${BRANCHES:-1} CONDITION=${CONDITION:-all}
N3_MODELS=${N3_MODELS:-rmm} N3_LIMIT=${N3_LIMIT:-50} PARALLEL=${PARALLEL:-8}
NAVCHAT=${NAVCHAT:-build/clients/navchat}
DATA=$T/real
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
mkdir -p "$OUT"
for split in $SPLITS; do
  for model in "$@"; do
    name=${model%%=*} spec=${model#*=}
    nav=${spec%%:*} speaker=${spec#*:}
    for guide in $GUIDES; do
      policy=scripted
      [[ $guide == learned ]] && policy="learned:$speaker"
      for n in $BRANCHES; do
        limit=0
        if [[ $n != 1 ]]; then
          [[ " $N3_MODELS " == *" $name "* ]] || continue
          limit=$N3_LIMIT
        fi
        dir="$OUT/$split~$name~$guide~N$n~$CONDITION"
        if [[ -f $dir/summary.json ]]; then echo "[compare_rmm] $dir: done" >&2; continue; fi
        mkdir -p "$dir"
        rm -f "$dir/up.json"
        "$NAVCHAT" up --data "$DATA" --hidden-splits "$split" --navigator-policy "learned:$nav" \
          --questioner "learned:$speaker" --guide-policy "$policy" --log-dir "$dir/logs" > "$dir/up.json" &
        up=$!
        until grep -q coordinator "$dir/up.json" 2>/dev/null; do kill -0 $up || exit 1; sleep 0.2; done
        coord=$(sed 's/.*"coordinator":"\([^"]*\)".*/\1/' "$dir/up.json")
        start=$(date +%s%N)
        "$NAVCHAT" eval --coordinator "$coord" --token-file "$dir/logs/tokens.json" --split "$split" \
          --history "$CONDITION" --branches "$n" --limit "$limit" --out "$dir" --resume --parallel "$PARALLEL" --quiet \
          --references "$DATA/cvdn/$split.json" | tee "$dir/table.txt"
        echo "{\"wall_ms\": $(( ($(date +%s%N) - start) / 1000000 ))}" > "$dir/wall.json"
        kill -INT $up
        wait $up
      done
    done
  done
done
