#!/usr/bin/env bash
# README.md's commands 1 and 2 on a bare Debian 12 root: debootstrap --variant=minbase bookworm into ROOT
# (with bookworm-updates and the security archive, as an installed machine has them), git and
# ca-certificates in it, this checkout's HEAD cloned into ROOT/work/main with SHARED beside it
# (ROOT/work/shared, bound read-only), /proc, /sys and /dev bound recursively (/dev/pts, /dev/shm with
# it), resolv.conf copied; then each command, taken from README.md's first sh block, in a chroot as root in
# ROOT/work/main, its output to ROOT/work/command-N.log too, and its exit code and wall time printed.
# Everything mounted is unmounted on exit. Exits 1 if a command failed.
#   bench/fresh_root.sh [--reuse-root] [--worktree] [--only-install] [--command N] [--no-host-ca] [ROOT] [SHARED]
#   (ROOT: /var/tmp/navchat-fresh-root; SHARED: the checkout's ../shared; MIRROR: http://deb.debian.org/debian)
# --reuse-root: keep ROOT's system (and the clone's build folder; the clone moves to HEAD), else ROOT is
# made afresh. --worktree: the working tree's files (tracked and untracked, not ignored) over the clone,
# uncommitted changes included. --only-install: `bash deploy/install-deps.sh` in place of the README commands.
# --command N: README command N alone (1: set-up and demo; 2: the tests).
# The host's local CA certificates are trusted in the root (below) unless --no-host-ca.
# Needs root on the host (debootstrap, mount, chroot); installs debootstrap there if it is missing.
set -euo pipefail
REUSE=0 WORKTREE=0 ONLY_INSTALL=0 HOST_CA=1 ONLY_COMMAND=0 positional=() next_is_command=0
for a in "$@"; do
  if [ $next_is_command -eq 1 ]; then
    case $a in 1|2) ONLY_COMMAND=$a ;; *) echo "fresh_root: --command $a: expected 1 or 2" >&2; exit 2 ;; esac
    next_is_command=0
    continue
  fi
  case $a in
    --command) next_is_command=1 ;;
    --reuse-root) REUSE=1 ;;
    --worktree) WORKTREE=1 ;;
    --only-install) ONLY_INSTALL=1 ;;
    --no-host-ca) HOST_CA=0 ;;
    -h|--help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "fresh_root: unknown option $a" >&2; exit 2 ;;
    *) positional+=("$a") ;;
  esac
done
[ $next_is_command -eq 0 ] || { echo "fresh_root: --command needs N (1 or 2)" >&2; exit 2; }
REPO=$(cd "$(dirname "$0")/.." && pwd)
ROOT=${positional[0]:-/var/tmp/navchat-fresh-root}
SHARED=${positional[1]:-$REPO/../shared}
MIRROR=${MIRROR:-http://deb.debian.org/debian}
say() { echo "[fresh_root $(date +%T)] $*" >&2; }
[ "$(id -u)" -eq 0 ] || { echo "fresh_root: needs root (debootstrap, mount, chroot)" >&2; exit 1; }
[ -d "$SHARED" ] || { echo "fresh_root: no SHARED folder $SHARED (the real data's ../shared)" >&2; exit 1; }
mkdir -p "$ROOT"
ROOT=$(cd "$ROOT" && pwd) SHARED=$(cd "$SHARED" && pwd)
[ "$ROOT" != / ] || { echo "fresh_root: ROOT may not be /" >&2; exit 2; }

# The README's set-up block: its lines that are not comments, in order (command 1, command 2).
mapfile -t commands < <(awk '/^```sh$/ && !seen { inside = 1; seen = 1; next } inside && /^```/ { exit }
  inside && !/^[[:space:]]*(#|$)/' "$REPO/README.md")
[ ${#commands[@]} -eq 2 ] || { echo "fresh_root: README.md's first sh block has ${#commands[@]} commands, not 2" >&2; exit 1; }
[ $ONLY_COMMAND -eq 0 ] || commands=("${commands[ONLY_COMMAND - 1]}")
[ $ONLY_INSTALL -eq 0 ] || commands=("bash deploy/install-deps.sh")

# Mount points under ROOT, deepest first.
mounts() { awk -v r="$ROOT" '$5 == r || index($5, r "/") == 1 { print $5 }' /proc/self/mountinfo | sort -r; }
unmount_all() {
  local m
  for m in $(mounts); do
    umount "$m" 2> /dev/null || umount -l "$m" 2> /dev/null || true
  done
}
trap unmount_all EXIT
unmount_all  # a run killed before its trap
[ -z "$(mounts)" ] || { echo "fresh_root: cannot unmount under $ROOT: $(mounts | tr '\n' ' ')" >&2; exit 1; }

command -v debootstrap > /dev/null || { say "installing debootstrap on the host"; apt-get install -y -qq debootstrap > /dev/null; }
if [ $REUSE -eq 0 ] && [ -n "$(ls -A "$ROOT")" ]; then
  say "removing the old $ROOT"
  rm -rf --one-file-system "$ROOT"
  mkdir -p "$ROOT"
fi
t0=$(date +%s)
if [ ! -f "$ROOT/.navchat-debootstrapped" ]; then
  say "debootstrap --variant=minbase bookworm $ROOT $MIRROR"
  debootstrap --variant=minbase bookworm "$ROOT" "$MIRROR" > "$ROOT.debootstrap.log" 2>&1 \
    || { tail -20 "$ROOT.debootstrap.log" >&2; exit 1; }
  security=${MIRROR%/debian}/debian-security
  [[ $MIRROR == */debian ]] || security=http://deb.debian.org/debian-security
  printf 'deb %s bookworm main\ndeb %s bookworm-updates main\ndeb %s bookworm-security main\n' \
    "$MIRROR" "$MIRROR" "$security" > "$ROOT/etc/apt/sources.list"
  touch "$ROOT/.navchat-debootstrapped"
  say "debootstrap: $(( $(date +%s) - t0 )) s, $(chroot "$ROOT" dpkg-query -W -f='.\n' | wc -l) packages"
fi

for d in proc sys dev; do
  mount --rbind "/$d" "$ROOT/$d"
  mount --make-rslave "$ROOT/$d"  # unmounting them here must not unmount the host's
done
mountpoint -q "$ROOT/dev/pts" || mount -t devpts devpts "$ROOT/dev/pts"
cp -L /etc/resolv.conf "$ROOT/etc/resolv.conf"
# A login's environment: nothing of this shell's (PATH, pyenv, proxies) but the terminal.
in_root() {
  chroot "$ROOT" /usr/bin/env -i HOME=/root USER=root LOGNAME=root SHELL=/bin/bash TERM="${TERM:-xterm}" LANG=C.UTF-8 \
    PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin /bin/bash -c "$1"
}
if [ ! -f "$ROOT/.navchat-git" ]; then
  t1=$(date +%s)
  in_root "export DEBIAN_FRONTEND=noninteractive; apt-get update -qq && apt-get install -y -qq --no-install-recommends git ca-certificates > /dev/null"
  touch "$ROOT/.navchat-git"
  say "git, ca-certificates: $(( $(date +%s) - t1 )) s"
fi
# The host's own CAs (/usr/local/share/ca-certificates: a network whose proxy re-signs TLS) trusted in the
# root too, as a machine on this network would need them (npm ci reaches registry.npmjs.org over TLS).
cas=()
[ $HOST_CA -eq 0 ] || { shopt -s nullglob; cas=(/usr/local/share/ca-certificates/*.crt); shopt -u nullglob; }
if [ ${#cas[@]} -gt 0 ]; then
  cp "${cas[@]}" "$ROOT/usr/local/share/ca-certificates/"
  in_root "update-ca-certificates > /dev/null 2>&1"
  say "trusting the host's ${#cas[@]} local CA certificates in the root (--no-host-ca: not)"
fi

head=$(git -C "$REPO" rev-parse HEAD)
mkdir -p "$ROOT/work/shared"
if [ -d "$ROOT/work/main/.git" ]; then
  git -C "$ROOT/work/main" fetch -q "$REPO" HEAD
  git -C "$ROOT/work/main" checkout -q -f --detach FETCH_HEAD
  git -C "$ROOT/work/main" clean -q -f -d  # not -x: the build folder stays
else
  git clone -q --no-hardlinks "$REPO" "$ROOT/work/main"
  git -C "$ROOT/work/main" checkout -q --detach "$head"
fi
if [ $WORKTREE -eq 1 ]; then
  (cd "$REPO" && git ls-files -z --cached --others --exclude-standard \
    | while IFS= read -r -d '' f; do if [ -e "$f" ]; then printf '%s\0' "$f"; fi; done | tar --null -T - -cf -) \
    | tar -xf - -C "$ROOT/work/main"
  say "clone: $head with the working tree's changes"
else
  [ -z "$(git -C "$REPO" status --porcelain --untracked-files=no)" ] || say "note: uncommitted changes are not in the clone (--worktree)"
  say "clone: $head"
fi
mount --bind "$SHARED" "$ROOT/work/shared"
mount -o remount,bind,ro "$ROOT/work/shared"

status=0 report=()
for k in "${!commands[@]}"; do
  n=$((k + 1)) log=$ROOT/work/command-$((k + 1)).log
  say "command $n: ${commands[k]}"
  start=$(date +%s.%N)
  rc=0
  in_root "cd /work/main && ${commands[k]}" 2>&1 | tee "$log" || rc=$?
  wall=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.0f", b - a }')
  report+=("command $n: exit $rc, ${wall} s (log: $log)")
  say "${report[-1]}"
  [ $rc -eq 0 ] || status=1
done
printf 'fresh_root: %s\n' "${report[@]}"
exit $status
