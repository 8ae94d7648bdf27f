#!/usr/bin/env bash
# The navigator's history-encoding cache (agents/history_cache.h), as a ratio in one run: N=3 evaluation
# through a navigator with the cache (navchat up's, --history-cache 64) and one without (--history-cache 0).
#   bench/history_cache.sh WORLD NAV_CKPT OUT [N3_LIMIT]
exec "$(dirname "$0")/navigator_ab.sh" "$1" "$2" "$3" "${4:-6}" val_unseen --history-cache 0
