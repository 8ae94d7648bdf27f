#!/usr/bin/env python3
"""navchat up grants least privilege: no agent process is handed the admin credential; a learned (or
any non-teacher) navigator gets no planner-view credential at all; the teacher gets the oracle credential,
which reads no hidden split.

Usage: least_privilege_test.py --bin BUILD_DIR
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile


def children(pid):
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


def cmdline(pid):
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return [a.decode() for a in f.read().split(b"\0") if a]


def check(navchat, policy, tmp):
    logs = os.path.join(tmp, policy)
    up = subprocess.Popen([navchat, "up", "--log-dir", logs, "--navigator-policy", policy,
                           "--hidden-splits", "sample"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        json.loads(up.stdout.readline())
        creds = {c["name"]: c for c in json.load(open(os.path.join(logs, "credentials.json")))["credentials"]}
        admin = creds["admin"]["token"]
        procs = {os.path.basename(cmdline(p)[0]): cmdline(p) for p in children(up.pid)}
        assert set(procs) >= {"navchat-sim", "navchat-navigator", "navchat-guide", "navchat-coordinator"}, procs
        for name, args in procs.items():
            if name == "navchat-sim":
                continue
            given = [open(args[i + 1]).read().strip() for i, a in enumerate(args) if a.endswith("token-file")]
            assert admin not in given and admin not in " ".join(args), f"{name} was handed the admin credential: {args}"
        nav = procs["navchat-navigator"]
        if policy == "teacher":
            i = nav.index("--oracle-token-file")
            token = open(nav[i + 1]).read().strip()
            holder = [c for c in creds.values() if c["token"] == token]
            assert holder and holder[0]["role"] == "guide" and holder[0].get("oracle") and not holder[0].get("trusted"), holder
        else:
            assert "--oracle-token-file" not in nav, nav
        print(f"{policy}: no admin credential handed out; navigator args {nav[1:]}")
    finally:
        up.send_signal(signal.SIGINT)
        up.wait(60)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    a = ap.parse_args()
    navchat = os.path.abspath(f"{a.bin}/clients/navchat")
    with tempfile.TemporaryDirectory() as tmp:
        check(navchat, "random", tmp)
        check(navchat, "teacher", tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
