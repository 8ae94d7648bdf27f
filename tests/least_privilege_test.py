#!/usr/bin/env python3
"""navchat up grants least privilege: no agent process is handed the admin credential; a learned (or
any non-teacher) navigator gets no planner-view credential at all; the teacher gets the oracle credential,
which reads no hidden split. And the agent servers and the coordinator check their callers themselves:
an unknown token or the wrong role is refused by them, before anything reaches the simulator.

Usage: least_privilege_test.py --bin BUILD_DIR --proto-dir PROTO_DIR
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
        if policy == "random":
            check_callers(json.loads(open(os.path.join(logs, "stack.json")).read()), creds)
    finally:
        up.send_signal(signal.SIGINT)
        up.wait(60)


def check_callers(stack, creds):
    import grpc
    pb, rpc, apb, arpc = STUBS
    nav = arpc.NavigatorStub(grpc.insecure_channel(stack["navigator"]))
    guide = arpc.GuideStub(grpc.insecure_channel(stack["guide"]))
    coord = arpc.CoordinatorStub(grpc.insecure_channel(stack["coordinator"]))

    def code(call, token):
        try:
            call(metadata=[("authorization", "Bearer " + token)])
            return grpc.StatusCode.OK, ""
        except grpc.RpcError as e:
            return e.code(), e.details()

    roll = lambda **kw: nav.Rollout(apb.RolloutRequest(session_id="x", target="plant", max_actions=1), timeout=10, **kw)
    answer = lambda **kw: guide.Answer(apb.AnswerRequest(session_id="x", target="plant", question="where?"), timeout=10, **kw)
    play = lambda **kw: coord.PlayGame(apb.PlayGameRequest(episode_id="0"), timeout=30, **kw)
    run = lambda **kw: coord.CreateRun(pb.CreateRunRequest(split="sample"), timeout=10, **kw)
    unknown = "not-a-credential-of-this-stack"
    for name, call in (("navigator Rollout", roll), ("guide Answer", answer), ("coordinator PlayGame", play)):
        c, msg = code(call, unknown)
        assert c == grpc.StatusCode.UNAUTHENTICATED and "unknown bearer token" in msg, (name, c, msg)
    for name, call, token, role in (("navigator Rollout", roll, creds["guide"]["token"], "guide"),
                                    ("guide Answer", answer, creds["eval"]["token"], "evaluator"),
                                    ("coordinator PlayGame", play, creds["guide"]["token"], "guide"),
                                    ("coordinator CreateRun", run, creds["coordinator"]["token"], "navigator")):
        c, msg = code(call, token)
        assert c == grpc.StatusCode.PERMISSION_DENIED and "needs the" in msg, (name, role, c, msg)
    c, _ = code(play, creds["eval"]["token"])
    assert c == grpc.StatusCode.OK, c
    print("the agent servers and the coordinator refuse unknown callers and wrong roles themselves")


STUBS = None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--proto-dir", required=True)
    a = ap.parse_args()
    global STUBS
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import navchat_py
    STUBS = navchat_py.build_stubs(a.proto_dir, agents=True)
    navchat = os.path.abspath(f"{a.bin}/clients/navchat")
    with tempfile.TemporaryDirectory() as tmp:
        check(navchat, "random", tmp)
        check(navchat, "teacher", tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
