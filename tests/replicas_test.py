"""Scale-out on loopback: three navchat-sim replicas sharing one token key, two navchat-navigator
replicas, one guide and one coordinator, every client on round_robin over the replica lists. An
evaluation of the teacher (N=3: forks, branch rollouts, the chosen branch replayed; val_seen, since an
oracle never reads a hidden split's planner view) runs undisturbed once; then again
while one simulator replica is SIGKILLed and one navigator replica SIGTERMed (it drains) mid-evaluation.
The second finishes with no failed and no lost game, and its results files equal the first's. The
simulator calls were spread over the replicas (each adopted sessions made by others). Also: a second
navchat-sim on a port in use exits non-zero; a replica with another key refuses a state with a clear
error; a shard spec and a state of another session are refused by name.

usage: /usr/bin/python3 replicas_test.py --bin BUILD --proto-dir proto
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.dirname(__file__))
import navchat_py  # noqa: E402

args, pb, rpc, apb, arpc = navchat_py.stack_setup()
import grpc  # noqa: E402

B = args.bin
NAVCHAT = os.path.join(B, "clients/navchat")
SIM = os.path.join(B, "server/navchat-sim")
T = {"nav": "nav-" + "n" * 20, "guide": "guide-" + "g" * 20, "eval": "eval-" + "e" * 20, "oracle": "orc-" + "o" * 20}
tmp = tempfile.mkdtemp(prefix="navchat_replicas_")
checks = navchat_py.Checks()
servers = navchat_py.Servers(tmp)
free_port = navchat_py.free_port


def serve(binary, name, *a):
    """Starts a server (on a port a list can name); returns (proc, info)."""
    return servers.start(binary, name, "--shutdown-grace-seconds", "5", "--metrics-address", "127.0.0.1:0", *a)


def read(path):
    with open(path) as f:
        return f.read()


def metric(info, name):
    text = urllib.request.urlopen(info["metrics"], timeout=10).read().decode()
    for line in text.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[-1])
    return 0.0


try:
    world = os.path.join(tmp, "world")
    subprocess.run([NAVCHAT, "world", "generate", "--houses", "6", "--seed", "5", "--out", world], check=True,
                   capture_output=True)
    key = os.path.join(tmp, "token.key")
    with open(key, "wb") as f:
        f.write(os.urandom(48))
    creds = navchat_py.write_credentials(os.path.join(tmp, "creds.json"), T)
    common = ["--data", world, "--credentials", creds, "--token-key-file", key]
    sims = []
    for k in range(3):
        port = free_port()
        sims.append(serve(SIM, "sim%d" % k, "--address", "127.0.0.1:%d" % port, *common,
                          "--hidden-splits", "val_unseen,test"))
    sim_target = "ipv4:" + ",".join(info["listening"] for _, info in sims)
    navs = []
    for k in range(2):
        navs.append(serve(os.path.join(B, "agents/navchat-navigator"), "nav%d" % k, "--address",
                          "127.0.0.1:%d" % free_port(), "--sim", sim_target, "--data", world, "--policy", "teacher",
                          "--oracle-token", T["oracle"], "--credentials", creds, "--drain-seconds", "1"))
    nav_target = "ipv4:" + ",".join(info["listening"] for _, info in navs)
    guide, guide_info = serve(os.path.join(B, "agents/navchat-guide"), "guide", "--address",
                              "127.0.0.1:%d" % free_port(), "--sim", sim_target, "--data", world, "--policy",
                              "scripted", "--token", T["guide"], "--credentials", creds)
    coord, coord_info = serve(os.path.join(B, "server/navchat-coordinator"), "coordinator", "--address",
                              "127.0.0.1:%d" % free_port(), "--sim", sim_target, "--navigator", nav_target,
                              "--guide", guide_info["listening"], "--navigator-token", T["nav"], "--credentials", creds,
                              "--call-deadline-seconds", "30")

    def evaluate(out, **kw):
        return subprocess.Popen([NAVCHAT, "eval", "--coordinator", coord_info["listening"], "--token", T["eval"],
                                 "--split", "val_seen", "--history", "all", "--branches", "3", "--parallel", "2",
                                 "--out", out, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                **kw)

    # 1. Undisturbed.
    ref = os.path.join(tmp, "ref")
    e = evaluate(ref)
    out, err = e.communicate(timeout=600)
    summary = json.loads(read(os.path.join(ref, "summary.json"))) if e.returncode == 0 else {"conditions": [{}]}
    c = summary["conditions"][0]
    games = c.get("games", 0)
    checks.check(e.returncode == 0 and games >= 3 and c.get("failed") == 0 and c.get("scored") == games,
                 "an N=3 evaluation over 3 simulator and 2 navigator replicas plays and scores %d games (%s)"
                 % (games, err.strip()[-200:]))
    spread = [metric(info, 'navchat_rpcs_total{method="Observe",code="OK"}') for _, info in sims]
    adopted = [metric(info, "navchat_sessions_adopted_total") for _, info in sims]
    checks.check(all(x > 0 for x in spread) and all(x > 0 for x in adopted),
                 "every simulator replica served calls (Observe %s) and adopted sessions from the others' states %s"
                 % (spread, adopted))

    # 2. The same while a simulator replica is SIGKILLed and a navigator replica SIGTERMed.
    hit = os.path.join(tmp, "disturbed")
    e = evaluate(hit)
    log = os.path.join(hit, "games.jsonl")
    deadline = time.time() + 120
    while time.time() < deadline and not (os.path.exists(log) and os.path.getsize(log) > 0):
        time.sleep(0.01)
    at_kill = len(read(log).splitlines()) if os.path.exists(log) else 0
    sims[0][0].kill()
    navs[0][0].send_signal(signal.SIGTERM)
    out, err = e.communicate(timeout=600)
    nav_rc = navs[0][0].wait(timeout=30)
    lines = [json.loads(x) for x in read(log).splitlines()] if os.path.exists(log) else []
    failed = [x for x in lines if not x["ok"]]
    checks.check(e.returncode == 0 and len(lines) == games and not failed and at_kill < games,
                 "with a simulator replica killed and a navigator replica stopped after %d of %d games: %d games, none "
                 "failed, none lost (%s)" % (at_kill, games, len(lines),
                                             (failed[0]["error"][:120] if failed else err.strip()[-200:])))
    same = all(os.path.exists(os.path.join(hit, f)) and read(os.path.join(ref, f)) == read(os.path.join(hit, f))
               for f in ("results_all.json", "gps_all.csv", "summary.json"))
    checks.check(same, "its results_all.json, gps_all.csv and summary.json equal the undisturbed run's")
    checks.check(nav_rc == 0, "the SIGTERMed navigator replica drained and exited 0 (rc %s)" % nav_rc)

    # 3. Bad input: a state signed with another key, a state of another session; a port in use.
    other_key = os.path.join(tmp, "other.key")
    with open(other_key, "wb") as f:
        f.write(os.urandom(48))
    foreign, foreign_info = serve(SIM, "foreign", "--address", "127.0.0.1:%d" % free_port(), "--data", world,
                                  "--credentials", creds, "--token-key-file", other_key)
    # A client that keeps its sessions' states says so; the server then signs them into its responses.
    md = [("authorization", "Bearer " + T["nav"]), ("navchat-client-held", "1")]
    live = rpc.SimulatorStub(grpc.insecure_channel(sims[1][1]["listening"]))
    episode = live.ListEpisodes(pb.ListEpisodesRequest(split="val_seen"), metadata=md, timeout=10).episodes[0].episode_id
    obs = live.StartSession(pb.StartSessionRequest(episode_id=episode), metadata=md, timeout=10).observation
    other = live.StartSession(pb.StartSessionRequest(episode_id=episode), metadata=md, timeout=10).observation
    peer = rpc.SimulatorStub(grpc.insecure_channel(sims[2][1]["listening"]))
    moved = peer.Act(pb.ActRequest(session_id=obs.session_id, action=pb.ACTION_LEFT, state=obs.state), metadata=md,
                     timeout=10).observation
    checks.check(moved.session_id == obs.session_id and moved.steps == 1,
                 "another replica serves the session from its state, under the same id")
    try:
        rpc.SimulatorStub(grpc.insecure_channel(foreign_info["listening"])).Observe(
            pb.ObserveRequest(session_id=obs.session_id, state=moved.state), metadata=md, timeout=10)
        checks.check(False, "a replica with another token key refuses the state")
    except grpc.RpcError as err_:
        checks.check(err_.code() == grpc.StatusCode.INVALID_ARGUMENT and "another key" in err_.details(),
                     "a replica with another token key refuses the state: %s" % err_.details())
    try:
        peer.Observe(pb.ObserveRequest(session_id=other.session_id, state=moved.state), metadata=md, timeout=10)
        checks.check(False, "the state of another session is refused")
    except grpc.RpcError as err_:
        checks.check(err_.code() == grpc.StatusCode.INVALID_ARGUMENT and "not of" in err_.details(),
                     "the state of another session is refused: %s" % err_.details())
    nowhere = subprocess.run([NAVCHAT, "eval", "--coordinator", "dns:///nothing.invalid:50054", "--token", T["eval"],
                              "--out", os.path.join(tmp, "nowhere")], capture_output=True, text=True, timeout=60)
    checks.check(nowhere.returncode != 0 and "cannot connect" in nowhere.stderr and "nothing.invalid" in nowhere.stderr,
                 "a target that resolves to nothing is named: %s" % nowhere.stderr.strip()[-120:])
    taken = sims[1][1]["listening"]
    second = subprocess.run([SIM, "--address", taken, "--credentials", creds], capture_output=True, text=True, timeout=30)
    checks.check(second.returncode != 0 and "cannot listen" in second.stderr,
                 "a second navchat-sim on a port in use exits %d: %s" % (second.returncode, second.stderr.strip()[-100:]))
finally:
    servers.stop()
checks.finish()
