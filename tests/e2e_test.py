"""End to end with all four processes on loopback: navchat-sim, navchat-navigator, navchat-guide and
navchat-coordinator, driven through `navchat eval`, `navchat replay`, `navchat up` and the gRPC stubs.

A game with the scripted guide and the teacher reaches the goal; N=3 forks 27 branches (3 questions x 3
answers x 3 action sequences, one argmax and two sampled) that run concurrently and keeps the most
probable sequence; the guide killed mid-evaluation and
restarted loses no episode; --resume after a killed run gives the same results files as an
uninterrupted run; replay reproduces a game; a navigator credential cannot obtain scores; navchat up
stops everything on Ctrl-C."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
import navchat_py  # noqa: E402

args, pb, rpc, apb, arpc = navchat_py.stack_setup()
import grpc  # noqa: E402

B = args.bin
NAVCHAT = os.path.join(B, "clients/navchat")
T = {"nav": "nav-" + "n" * 20, "nav2": "nav2-" + "m" * 20, "guide": "guide-" + "g" * 20,
     "eval": "eval-" + "e" * 20, "admin": "admin-" + "a" * 20}
tmp = tempfile.mkdtemp(prefix="navchat_e2e_")
checks = navchat_py.Checks()
procs = []


free_port = navchat_py.free_port


def serve(binary, *a, log=None):
    """Starts a server; returns (process, address) once it prints its address."""
    err = open(os.path.join(tmp, (log or os.path.basename(binary)) + ".log"), "a")
    p = subprocess.Popen([binary, "--shutdown-grace-seconds", "1", *a], stdout=subprocess.PIPE, stderr=err, text=True)
    line = p.stdout.readline()
    if not line:
        raise RuntimeError("%s exited before serving (rc %s); see %s" % (binary, p.wait(), err.name))
    procs.append(p)
    return p, json.loads(line)["listening"]


def navchat(*a, check=False, **kw):
    r = subprocess.run([NAVCHAT, *a], capture_output=True, text=True, **kw)
    if check and r.returncode != 0:
        print(r.stdout, r.stderr)
    return r


def read_file(path):
    with open(path) as f:
        return f.read()


try:
    world = os.path.join(tmp, "world")
    subprocess.run([NAVCHAT, "world", "generate", "--houses", "6", "--seed", "3", "--out", world], check=True,
                   capture_output=True)
    creds = os.path.join(tmp, "creds.json")
    with open(creds, "w") as f:
        json.dump({"credentials": [
            {"name": "coord", "role": "navigator", "token": T["nav"]},
            {"name": "other", "role": "navigator", "token": T["nav2"]},
            {"name": "guide", "role": "guide", "token": T["guide"], "trusted": True},
            {"name": "eval", "role": "evaluator", "token": T["eval"]},
            {"name": "root", "role": "admin", "token": T["admin"]}]}, f)
    sim, sim_addr = serve(os.path.join(B, "server/navchat-sim"), "--address", "127.0.0.1:0", "--data", world,
                          "--credentials", creds, "--hidden-splits", "val_unseen,test")
    nav_args = [os.path.join(B, "agents/navchat-navigator"), "--address", "127.0.0.1:%d" % free_port(), "--sim", sim_addr,
                "--data", world, "--policy", "teacher", "--oracle-token", T["admin"]]
    navigator, nav_addr = serve(*nav_args)
    guide_port = free_port()
    guide_args = [os.path.join(B, "agents/navchat-guide"), "--address", "127.0.0.1:%d" % guide_port, "--sim", sim_addr,
                  "--data", world, "--policy", "scripted", "--token", T["guide"]]
    guide, guide_addr = serve(*guide_args)
    coord_args = [os.path.join(B, "server/navchat-coordinator"), "--address", "127.0.0.1:%d" % free_port(), "--sim",
                  sim_addr, "--navigator", nav_addr, "--guide", guide_addr, "--navigator-token", T["nav"],
                  "--guide-name", "guide"]
    coordinator, coord_addr = serve(*coord_args)

    # 1. The teacher with the scripted guide reaches the goal, through the coordinator.
    ref = os.path.join(tmp, "ref")
    r = navchat("eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                "--history", "target,all", "--out", ref, "--quiet", check=True)
    checks.check(r.returncode == 0, "eval of the teacher over val_unseen exits 0")
    summary = json.loads(read_file(os.path.join(ref, "summary.json")))
    games = summary["conditions"][0]["games"]
    checks.check(games >= 3 and all(c["success_rate"] == 1.0 and c["failed"] == 0 for c in summary["conditions"]),
                 "every teacher game of %d reaches the goal room, under both conditions" % games)
    checks.check("t_O" in r.stdout and "QA_{1:i-1}" in r.stdout and "val_unseen N=1" in r.stdout, "the table is printed")
    checks.check(all(os.path.exists(os.path.join(ref, f)) for f in
                     ("results_all.json", "results_target.json", "gps_all.csv", "gp_per_question.png")),
                 "results JSON, GP CSV and the PNG plot are written")
    results = json.loads(read_file(os.path.join(ref, "results_all.json")))
    checks.check(len(results) == games and all("trajectory" in x and "inst_idx" in x for x in results),
                 "results_all.json has one entry per game in the RMM/CVDN format")
    lines = [json.loads(x) for x in read_file(os.path.join(ref, "games.jsonl")).splitlines()]
    checks.check(not any("end_panos" in json.dumps(x) for x in lines), "the game log carries no goal")

    # 1b. Sharded: three shards merged give the unsharded run's files and table.
    shard_dirs = [os.path.join(tmp, "shard%d" % i) for i in range(3)]
    for i, d in enumerate(shard_dirs):
        navchat("eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen", "--history",
                "target,all", "--out", d, "--quiet", "--shard", "%d/3" % i, check=True)
    merged = os.path.join(tmp, "merged")
    m = navchat("eval", "merge", "--out", merged, *shard_dirs, check=True)
    same = all(read_file(os.path.join(ref, f)) == read_file(os.path.join(merged, f)) for f in
               ("results_all.json", "results_target.json", "gps_all.csv", "gps_target.csv", "summary.json"))
    table = r.stdout[:r.stdout.find("games played")].rsplit("\n", 1)[0]
    checks.check(m.returncode == 0 and same and m.stdout.startswith(table),
                 "eval --shard 0/3, 1/3, 2/3 then eval merge: the same results, GP CSVs, summary and table as unsharded")
    lines_merged = read_file(os.path.join(merged, "games.jsonl")).splitlines()
    checks.check(len(lines_merged) == 2 * games, "the merged games.jsonl holds every game once (%d)" % len(lines_merged))
    bad = navchat("eval", "--coordinator", coord_addr, "--token", T["eval"], "--shard", "3/2", "--out", os.path.join(tmp, "bad"))
    missing = navchat("eval", "merge", "--out", os.path.join(tmp, "bad2"), *shard_dirs[:2])
    checks.check(bad.returncode != 0 and "--shard '3/2'" in bad.stderr and missing.returncode != 0
                 and "shard 2/3 is missing" in missing.stderr,
                 "--shard 3/2 and a merge without shard 2 are refused, naming why (%s | %s)"
                 % (bad.stderr.strip()[:60], missing.stderr.strip()[:60]))

    # 2. A navigator credential gets a game but no score; the simulator refuses it Score.
    channel = grpc.insecure_channel(coord_addr)
    coord = arpc.CoordinatorStub(channel)
    episode = lines[0]["episode_id"]
    rec = coord.PlayGame(apb.PlayGameRequest(episode_id=episode), metadata=[("authorization", "Bearer " + T["nav2"])])
    checks.check(not rec.HasField("score") and "evaluator" in rec.score_error,
                 "a navigator's PlayGame has no score (%s)" % rec.score_error[:60])
    simstub = rpc.SimulatorStub(grpc.insecure_channel(sim_addr))
    obs = simstub.StartSession(pb.StartSessionRequest(episode_id=episode, guide="guide"),
                               metadata=[("authorization", "Bearer " + T["nav2"])]).observation
    try:
        simstub.Score(pb.ScoreRequest(session_id=obs.session_id), metadata=[("authorization", "Bearer " + T["nav2"])])
        checks.check(False, "Score as a navigator is refused")
    except grpc.RpcError as e:
        checks.check(e.code() == grpc.StatusCode.PERMISSION_DENIED, "Score as a navigator is PERMISSION_DENIED")
    r = navchat("eval", "--coordinator", coord_addr, "--token", T["nav2"], "--split", "val_unseen", "--limit", "2",
                "--out", os.path.join(tmp, "as-nav"), "--quiet")
    s = json.loads(read_file(os.path.join(tmp, "as-nav", "summary.json")))
    checks.check(s["conditions"][0]["scored"] == 0, "eval with a navigator credential scores nothing")

    # 3. Replay reproduces a game.
    r = navchat("replay", "--coordinator", coord_addr, "--token", T["eval"], "--log", os.path.join(ref, "games.jsonl"),
                "--episode", episode, "--history", "all", check=True)
    checks.check(r.returncode == 0 and json.loads(r.stdout)["identical"], "replay reproduces a teacher game exactly")

    # 4. The guide killed mid-evaluation and restarted: no episode lost, the same results.
    killed = os.path.join(tmp, "guide-killed")
    ev = subprocess.Popen([NAVCHAT, "eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                           "--history", "target,all", "--out", killed, "--quiet"], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    log = os.path.join(killed, "games.jsonl")
    deadline = time.time() + 30
    while time.time() < deadline and not (os.path.exists(log) and os.path.getsize(log) > 0):
        time.sleep(0.005)
    guide.kill()
    guide.wait()
    time.sleep(1.5)
    guide, _ = serve(*guide_args, log="navchat-guide-restarted")
    out, err = ev.communicate(timeout=120)
    n_lines = len(read_file(log).splitlines())
    checks.check(ev.returncode == 0 and n_lines == 2 * games,
                 "with the guide killed and restarted the eval finishes every game (rc %d, %d lines)" % (ev.returncode, n_lines))
    checks.check(all(read_file(os.path.join(killed, f)) == read_file(os.path.join(ref, f))
                     for f in ("results_all.json", "results_target.json")),
                 "and its results files equal the uninterrupted run's")

    def started(log):
        deadline = time.time() + 30
        while time.time() < deadline and not (os.path.exists(log) and os.path.getsize(log) > 0):
            time.sleep(0.005)

    def whole_lines(path):
        text = read_file(path)
        return text == "" or text.endswith("\n") and all(json.loads(l) for l in text.splitlines())

    # 4b. The navigator agent SIGKILLed mid-evaluation and restarted: no game lost, the same results.
    killed = os.path.join(tmp, "navigator-killed")
    ev = subprocess.Popen([NAVCHAT, "eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                           "--history", "target,all", "--out", killed, "--quiet"], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    started(os.path.join(killed, "games.jsonl"))
    navigator.send_signal(signal.SIGKILL)
    navigator.wait()
    time.sleep(1.0)
    navigator, _ = serve(*nav_args, log="navchat-navigator-restarted")
    out, err = ev.communicate(timeout=180)
    n_lines = len(read_file(os.path.join(killed, "games.jsonl")).splitlines())
    if ev.returncode != 0:  # games in flight at the kill failed: --resume plays them again
        r = navchat("eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                    "--history", "target,all", "--out", killed, "--quiet", "--resume")
        ev.returncode = r.returncode
    ok_lines = [x for x in map(json.loads, read_file(os.path.join(killed, "games.jsonl")).splitlines()) if x["ok"]]
    checks.check(ev.returncode == 0 and len(ok_lines) == 2 * games and whole_lines(os.path.join(killed, "games.jsonl")),
                 "with the navigator SIGKILLed and restarted every game is played (%d lines at first)" % n_lines)
    checks.check(all(read_file(os.path.join(killed, f)) == read_file(os.path.join(ref, f))
                     for f in ("results_all.json", "results_target.json", "gps_all.csv")),
                 "and its results files equal the uninterrupted run's")

    # 4c. The coordinator SIGKILLed mid-evaluation and restarted: --resume plays what was lost, the same results.
    killed = os.path.join(tmp, "coordinator-killed")
    ev = subprocess.Popen([NAVCHAT, "eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                           "--history", "target,all", "--out", killed, "--quiet", "--game-deadline-seconds", "20"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started(os.path.join(killed, "games.jsonl"))
    coordinator.send_signal(signal.SIGKILL)
    coordinator.wait()
    time.sleep(1.0)
    coordinator, _ = serve(*coord_args, log="navchat-coordinator-restarted")
    ev.communicate(timeout=180)
    checks.check(whole_lines(os.path.join(killed, "games.jsonl")), "no results line is half-written after the kill")
    r = navchat("eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                "--history", "target,all", "--out", killed, "--quiet", "--resume")
    ok_ids = [(x["history"], x["episode_id"]) for x in map(json.loads, read_file(os.path.join(killed, "games.jsonl")).splitlines())
              if x["ok"]]
    checks.check(r.returncode == 0 and len(ok_ids) == len(set(ok_ids)) == 2 * games,
                 "with the coordinator SIGKILLed and restarted, --resume plays every game once")
    checks.check(all(read_file(os.path.join(killed, f)) == read_file(os.path.join(ref, f))
                     for f in ("results_all.json", "results_target.json", "gps_all.csv")),
                 "and its results files equal the uninterrupted run's")

    # 5. --resume after the eval itself is killed gives the same results files.
    resumed = os.path.join(tmp, "resumed")
    ev = subprocess.Popen([NAVCHAT, "eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                           "--history", "target,all", "--out", resumed, "--quiet"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = os.path.join(resumed, "games.jsonl")
    while ev.poll() is None and not (os.path.exists(log) and len(read_file(log).splitlines()) >= 2):
        time.sleep(0.002)
    ev.kill()
    ev.wait()
    before = len(read_file(log).splitlines())
    r = navchat("eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                "--history", "target,all", "--out", resumed, "--quiet")
    checks.check(r.returncode != 0 and "--resume" in r.stderr, "a second run into the same folder needs --resume")
    r = navchat("eval", "--coordinator", coord_addr, "--token", T["eval"], "--split", "val_unseen",
                "--history", "target,all", "--out", resumed, "--quiet", "--resume", check=True)
    ids = [(x["history"], x["episode_id"]) for x in map(json.loads, read_file(log).splitlines())]
    checks.check(r.returncode == 0 and len(ids) == len(set(ids)) == 2 * games,
                 "--resume after a kill (%d games kept) plays each remaining game once" % before)
    checks.check(all(read_file(os.path.join(resumed, f)) == read_file(os.path.join(ref, f))
                     for f in ("results_all.json", "results_target.json", "gps_all.csv")),
                 "--resume gives the same results files as the uninterrupted run")

    # 6. RMM with N=3: 27 branches, concurrently, the most probable sequence kept; with a learned navigator.
    ckpt = os.path.join(tmp, "nav")
    subprocess.run([NAVCHAT, "train", "navigator", "--data", world, "--iterations", "3", "--batch", "4", "--hidden", "64",
                    "--target-cue", "--out", ckpt], check=True, capture_output=True)
    sizes = json.loads(read_file(os.path.join(ckpt, "manifest.json")))["sizes"]
    checks.check(sizes["hidden"] == 64 and sizes["target_cue"] is True,
                 "--hidden 64 --target-cue trains a navigator of that size with the cue (the learned navigator below plays it)")
    r = navchat("train", "navigator", "--data", world, "--iterations", "4", "--batch", "4", "--hidden", "64",
                "--out", ckpt, "--resume")
    checks.check(r.returncode != 0 and "trained with the target cue, this run without it (--target-cue)" in r.stderr,
                 "--resume without --target-cue fails saying so: %s" % r.stderr.strip()[-120:])
    r = navchat("train", "navigator", "--data", world, "--iterations", "4", "--batch", "4", "--hidden", "32",
                "--out", ckpt, "--resume")
    checks.check(r.returncode != 0 and "hidden size 64, not 32 (--hidden)" in r.stderr,
                 "--resume with another --hidden fails naming both sizes: %s" % r.stderr.strip()[-120:])
    r = navchat("train", "navigator", "--data", world, "--iterations", "1", "--batch", "4", "--hidden", "32",
                "--init", ckpt, "--out", os.path.join(tmp, "nav-init"))
    checks.check(r.returncode != 0 and "--hidden 32: --init %s has hidden size 64" % ckpt in r.stderr,
                 "--init with another --hidden fails naming both: %s" % r.stderr.strip()[-120:])
    tuned = os.path.join(tmp, "nav-tuned")
    navchat("train", "navigator", "--data", world, "--iterations", "1", "--batch", "4", "--init", ckpt, "--out", tuned, check=True)
    checks.check(json.loads(read_file(os.path.join(tuned, "manifest.json")))["sizes"]["target_cue"] is True,
                 "a fine-tune keeps its --init's target cue without the flag")
    _, nav2_addr = serve(os.path.join(B, "agents/navchat-navigator"), "--address", "127.0.0.1:0", "--sim", sim_addr,
                         "--data", world, "--policy", "learned:" + ckpt, log="navchat-navigator-learned")
    _, coord2_addr = serve(os.path.join(B, "server/navchat-coordinator"), "--address", "127.0.0.1:0", "--sim", sim_addr,
                           "--navigator", nav2_addr, "--guide", "127.0.0.1:%d" % guide_port, "--navigator-token",
                           T["nav"], "--guide-name", "guide", log="navchat-coordinator-learned")
    coord2 = arpc.CoordinatorStub(grpc.insecure_channel(coord2_addr))
    # A hidden split is scored only within an evaluation run (CreateRun), once an episode.
    run = coord2.CreateRun(pb.CreateRunRequest(split="val_unseen", max_actions=12),
                           metadata=[("authorization", "Bearer " + T["eval"])])
    opts = apb.GameOptions(branches=3, max_actions=12, seed=5, run_id=run.run_id)
    rec = coord2.PlayGame(apb.PlayGameRequest(episode_id=episode, options=opts), metadata=[("authorization", "Bearer " + T["eval"])])
    choice = rec.branch_choices[0]
    values = [b.value for b in choice.branches]
    sums = [sum(b.log_probs) for b in choice.branches]
    checks.check(len(choice.branches) == 27, "N=3 rolls out 27 branches")
    checks.check(sorted(set((b.question_index, b.answer_index, b.rollout_index) for b in choice.branches)) ==
                 [(q, a, k) for q in range(3) for a in range(3) for k in range(3)],
                 "3 questions x 3 answers x 3 action sequences")
    checks.check(choice.concurrent > 1, "the branches ran concurrently (at most %d in flight at once)" % choice.concurrent)
    checks.check(all(abs(v - m) < 1e-9 for v, m in zip(values, sums)), "each branch's value is its summed action log-probability")
    sampled_differ = any(list(choice.branches[i].actions) != list(choice.branches[i - i % 3].actions)
                         for i in range(27) if i % 3 > 0)
    checks.check(sampled_differ, "sampled action sequences leave the argmax one (the branches differ in actions, not only words)")
    top = max(values)
    checks.check(choice.chosen == min(i for i in range(27) if values[i] >= top - 1e-5),
                 "the chosen branch has the highest probability (ties within 1e-5: the first)")
    adopted = choice.adopted_actions
    kept = list(rec.actions[:adopted])
    checks.check(0 < adopted <= 4 and kept == list(choice.branches[choice.chosen].actions)[:adopted] and
                 rec.exchanges[0].answer == choice.branches[choice.chosen].answer,
                 "the game goes on with the chosen branch's dialogue and its first %d actions" % adopted)
    checks.check(len(rec.exchanges) < 2 or rec.exchanges[1].nav_idx == adopted,
                 "the next question comes after the adopted actions (every 4)")
    checks.check(rec.HasField("score"), "the evaluator's N=3 game is scored")
    n3 = os.path.join(tmp, "n3")
    r = navchat("eval", "--coordinator", coord2_addr, "--token", T["eval"], "--split", "val_unseen", "--branches", "3",
                "--limit", "2", "--out", n3, "--quiet", check=True)
    r2 = navchat("replay", "--coordinator", coord2_addr, "--token", T["eval"], "--log", os.path.join(n3, "games.jsonl"),
                 "--episode", json.loads(read_file(os.path.join(n3, "games.jsonl")).splitlines()[0])["episode_id"], check=True)
    checks.check(r.returncode == 0 and r2.returncode == 0 and json.loads(r2.stdout)["identical"],
                 "replay reproduces an N=3 game of the learned navigator, branch choices included")
    rec = coord2.PlayGame(apb.PlayGameRequest(episode_id=episode, options=apb.GameOptions(branches=3, budget=30, seed=5)),
                          metadata=[("authorization", "Bearer " + T["eval"])])
    # One N=3 question is 1 Ask + 3 Answers + 1 Fork + 27 Rollouts + Close + up to 4 Acts: more than 30, so
    # the game plays plain exchanges; the budget (Score and Close at the end included) bounds it.
    checks.check(rec.calls <= 30 and rec.end_reason in ("budget", "stopped") and len(rec.branch_choices) == 0,
                 "a budget of 30 calls bounds the game, N=3 steps it cannot afford become plain ones (%d calls, %s)"
                 % (rec.calls, rec.end_reason))
    rec = coord2.PlayGame(apb.PlayGameRequest(episode_id=episode, options=apb.GameOptions(branches=3, budget=60, seed=5)),
                          metadata=[("authorization", "Bearer " + T["eval"])])
    checks.check(rec.calls <= 60 and len(rec.branch_choices) == 1,
                 "a budget of 60 affords one N=3 question (%d calls, %s)" % (rec.calls, rec.end_reason))
    try:
        coord2.PlayGame(apb.PlayGameRequest(episode_id="no-such-episode"), metadata=[("authorization", "Bearer " + T["eval"])])
        checks.check(False, "an unknown episode is refused")
    except grpc.RpcError as e:
        checks.check(e.code() == grpc.StatusCode.NOT_FOUND, "an unknown episode is NOT_FOUND")
    try:
        coord2.PlayGame(apb.PlayGameRequest(episode_id=episode, options=apb.GameOptions(branches=9)),
                        metadata=[("authorization", "Bearer " + T["eval"])])
        checks.check(False, "branches=9 is refused")
    except grpc.RpcError as e:
        checks.check(e.code() == grpc.StatusCode.INVALID_ARGUMENT and "branches" in e.details(), "branches=9 is INVALID_ARGUMENT")

    # 7. navchat up: four processes, healthy, stopped by Ctrl-C; both agents take --speaker-max-batch (once
    # only the navigator did, and the guide exited before serving).
    up_logs = os.path.join(tmp, "up")
    up = subprocess.Popen([NAVCHAT, "up", "--data", world, "--navigator-policy", "teacher", "--log-dir", up_logs,
                           "--speaker-max-batch", "16"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    addrs = json.loads(up.stdout.readline())
    tokens = json.loads(read_file(addrs["tokens"]))
    info = arpc.CoordinatorStub(grpc.insecure_channel(addrs["coordinator"])).Describe(apb.DescribeRequest())
    checks.check(info.navigator.policy == "teacher" and info.guide.policy == "scripted", "navchat up serves all four")
    r = navchat("eval", "--coordinator", addrs["coordinator"], "--token-file", addrs["tokens"], "--split", "val_seen",
                "--limit", "2", "--out", os.path.join(tmp, "up-eval"), "--quiet")
    checks.check(r.returncode == 0, "navchat eval against navchat up, with its tokens file")
    up.send_signal(signal.SIGINT)
    rc = up.wait(timeout=30)
    time.sleep(0.2)
    refused = 0
    for name in ("simulator", "navigator", "guide", "coordinator"):
        host, port = addrs[name].rsplit(":", 1)
        s = socket.socket()
        try:
            s.connect((host, int(port)))
        except OSError:
            refused += 1
        s.close()
    checks.check(rc == 0 and refused == 4, "Ctrl-C stops navchat up and all four servers (rc %d, %d closed)" % (rc, refused))
    checks.check(oct(os.stat(addrs["tokens"]).st_mode & 0o777) == "0o600", "the tokens file is private")
finally:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
    if checks.failed:
        print("logs kept in", tmp)
    else:
        shutil.rmtree(tmp, ignore_errors=True)
checks.finish()
