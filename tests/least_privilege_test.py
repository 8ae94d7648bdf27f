#!/usr/bin/env python3
"""Least privilege, in fact: each process of `navchat up` and of `deploy/up.sh` holds only the secrets it
needs, and the servers check their callers themselves.

For every process the launcher starts, the test reads everything it was given: its command line, its
environment, every file or folder any of its arguments names (the credentials or callers file, token
files, the ledger, the data root), and every regular file it holds open (/proc/PID/fd). In none of it
may there be a secret the process does not need, and each secret it does need must be there:

  navchat-sim          the token key and the game-token key (its credentials file holds token hashes)
  navchat-navigator    the oracle token when its policy is the teacher; nothing otherwise
  navchat-guide        the trusted guide's token
  navchat-coordinator  the navigator token its games run under and the game-token key

The secrets are the five tokens (navigator, trusted guide, evaluator, oracle, admin: the operator's
tokens.json and oracle.token), the token key (session states, run ids) and the game-token key (per-game
navigator tokens). After a game, the agents' memory (/proc/PID/mem) holds no navigator token: the
navigator agent was called with a game token ("g1."), which reaches no other game's session, and
the coordinator's own credential never reached an agent. Then, against the running servers: an unknown token and
wrong roles are refused by the agent servers and the coordinator (UNAUTHENTICATED, PERMISSION_DENIED);
the simulator knows all five credentials from their hashes; and `navchat up`'s simulator keeps an audit
log, a score ledger and a token key in its log folder (an evaluation run appears in the first two).

Usage: least_privilege_test.py --bin BUILD_DIR --proto-dir PROTO_DIR
"""
import argparse
import json
import os
import re
import signal
import stat
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
SERVERS = ("navchat-sim", "navchat-navigator", "navchat-guide", "navchat-coordinator")


def needs(program, policy):
    """The secrets `program` needs (names as in secrets_of)."""
    return {"navchat-sim": {"token-key", "game-token-key"},
            "navchat-navigator": {"oracle"} if policy == "teacher" else set(),
            "navchat-guide": {"guide"},
            "navchat-coordinator": {"navigator", "game-token-key"}}[program]


def read(path):
    with open(path) as f:
        return f.read().strip()


def secrets_of(logs):
    """name -> value: the tokens the operator holds (tokens.json, oracle.token) and the two keys."""
    tokens = json.loads(read(os.path.join(logs, "tokens.json")))
    out = {k: tokens[k] for k in ("navigator", "guide", "evaluator", "admin")}
    out["oracle"] = read(os.path.join(logs, "oracle.token"))
    for key in ("token-key", "game-token-key"):
        assert os.path.exists(os.path.join(logs, key)), f"{logs}: no {key}"
        out[key] = read(os.path.join(logs, key))
    assert len(set(out.values())) == len(out), "two secrets are equal"
    return out


def descendants(pid):
    out = []
    for child in subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split():
        out += [int(child)] + descendants(int(child))
    return out


def cmdline(pid):
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return [a.decode() for a in f.read().split(b"\0") if a]


def servers_of(root):
    """program -> (pid, argv) for the navchat servers below process `root`."""
    out = {}
    for pid in descendants(root):
        try:
            argv = cmdline(pid)
        except OSError:
            continue
        if argv and os.path.basename(argv[0]) in SERVERS:
            out[os.path.basename(argv[0])] = (pid, argv)
    assert set(out) >= set(SERVERS) - {"navchat-guide"}, f"servers found: {sorted(out)}"
    return out


def given(pid, argv):
    """(where, bytes) for everything process `pid` was given: its command line and environment, each file
    or folder an argument names (relative to its working directory), each regular file it holds open."""
    out = [("its command line", "\0".join(argv[1:]).encode())]
    with open(f"/proc/{pid}/environ", "rb") as f:
        out.append(("its environment", f.read()))
    cwd = os.readlink(f"/proc/{pid}/cwd")
    seen = set()

    def add_file(path, where):
        real = os.path.realpath(path)
        if real in seen or not os.path.isfile(real) or os.path.getsize(real) > (64 << 20):
            return
        seen.add(real)
        with open(real, "rb") as f:
            out.append((where, f.read()))

    for a in argv[1:]:
        value = a.partition("=")[2] if a.startswith("--") and "=" in a else a
        for v in [value] + value.split(",") + value.split("=")[1:]:  # --episodes SPLIT=FILE, lists
            path = os.path.join(cwd, v) if v else ""
            if not v or not os.path.exists(path):
                continue
            if os.path.isdir(path):
                for root, _, files in os.walk(path):
                    for name in files:
                        add_file(os.path.join(root, name), f"{os.path.join(root, name)} (in {a})")
            else:
                add_file(path, f"{path} ({a})")
    fds = f"/proc/{pid}/fd"
    for fd in os.listdir(fds):
        try:
            if stat.S_ISREG(os.stat(os.path.join(fds, fd)).st_mode):
                add_file(os.path.join(fds, fd), f"open file {os.readlink(os.path.join(fds, fd))}")
        except OSError:
            continue
    return out


def check_holdings(label, servers, secrets, policy):
    wrong = []
    for program, (pid, argv) in sorted(servers.items()):
        things = given(pid, argv)
        held = {name for name, value in secrets.items() if any(value.encode() in data for _, data in things)}
        for name in sorted(held - needs(program, policy)):
            where = sorted({w.split(" (")[0] for w, data in things if secrets[name].encode() in data})
            wrong.append(f"{program} holds the {name} secret, which it does not need (in {', '.join(where)})")
        missing = needs(program, policy) & set(secrets) - held
        if missing:
            wrong.append(f"{program} lacks {sorted(missing)}: it was given {[w for w, _ in things]}")
        print(f"{label}: {program} holds {sorted(held) or 'no secret'} ({len(things)} things read)")
    assert not wrong, f"{label}:\n  " + "\n  ".join(wrong)


def memory(pid):
    """The bytes of process `pid`'s readable mappings (/proc/PID/mem; the test is its ancestor)."""
    out = []
    with open(f"/proc/{pid}/maps") as maps, open(f"/proc/{pid}/mem", "rb", 0) as mem:
        for line in maps:
            f = line.split()
            if "r" not in f[1] or (len(f) > 5 and f[5] in ("[vvar]", "[vsyscall]")):
                continue
            start, end = (int(x, 16) for x in f[0].split("-"))
            try:
                mem.seek(start)
                out.append(mem.read(end - start))
            except (OSError, ValueError, OverflowError):
                continue
    return b"".join(out)


GAME_TOKEN = re.compile(rb"g1\.[A-Za-z0-9_-]{8,}\.[A-Za-z0-9_-]{43}")


def check_game_tokens(label, stack, servers, secrets):
    """A game played through the coordinator: the navigator agent is called with game tokens only (found
    in its memory; the navigator token in no agent's), and such a token reaches no other session."""
    import grpc
    pb, rpc, apb, arpc = STUBS
    sim = rpc.SimulatorStub(grpc.insecure_channel(stack["simulator"]))
    coord = arpc.CoordinatorStub(grpc.insecure_channel(stack["coordinator"]))
    bearer = lambda token: [("authorization", "Bearer " + token), ("navchat-client-held", "1")]
    first = sim.ListEpisodes(pb.ListEpisodesRequest(split=stack["split"], page_size=1), timeout=10,
                             metadata=bearer(secrets["evaluator"])).episodes[0].episode_id
    other = sim.StartSession(pb.StartSessionRequest(episode_id=first, guide="guide"), timeout=10,
                             metadata=bearer(secrets["navigator"])).observation  # no game's session
    record = coord.PlayGame(apb.PlayGameRequest(episode_id=first), timeout=120, metadata=bearer(secrets["evaluator"]))
    agents = [p for p in ("navchat-navigator", "navchat-guide") if p in servers]
    held = {p: memory(servers[p][0]) for p in agents}
    for program, data in held.items():
        assert secrets["navigator"].encode() not in data, \
            f"{label}: {program} received the coordinator's navigator token (in its memory after a game)"
    found = sorted({t.decode() for t in GAME_TOKEN.findall(held["navchat-navigator"])})
    valid = []
    for token in found:  # memory may hold torn copies: the simulator says which are tokens
        try:
            sim.ListScenes(pb.ListScenesRequest(), timeout=10, metadata=bearer(token))
            valid.append(token)
        except grpc.RpcError:
            continue
    assert valid, f"{label}: no game token in the navigator agent's memory after a game ({len(found)} candidates)"
    for token in valid:
        try:
            sim.Observe(pb.ObserveRequest(session_id=other.session_id, state=other.state), timeout=10,
                        metadata=bearer(token))
            raise AssertionError(f"{label}: the navigator's game token observes another session")
        except grpc.RpcError as e:
            assert e.code() == grpc.StatusCode.PERMISSION_DENIED and "not a session of the game" in e.details(), \
                (label, e.code(), e.details())
    print(f"{label}: after a game ({record.end_reason}) the navigator agent holds {len(valid)} game token(s), "
          f"which reach no other session; no agent holds the navigator token")


def check_key_flags(bin_dir, tmp):
    """The coordinator takes no token key; a simulator refuses one key for both purposes."""
    key = os.path.join(tmp, "one-key")
    with open(key, "w") as f:
        f.write("k" * 64 + "\n")
    coord = subprocess.run([os.path.join(bin_dir, "server", "navchat-coordinator"), "--navigator-token", "x",
                            "--token-key-file", key], capture_output=True, text=True, timeout=30)
    assert coord.returncode != 0 and "--game-token-key-file" in coord.stderr, (coord.returncode, coord.stderr)
    sim = subprocess.run([os.path.join(bin_dir, "server", "navchat-sim"), "--credential", "admin:a:" + "t" * 32,
                          "--token-key-file", key, "--game-token-key-file", key], capture_output=True, text=True,
                         timeout=30)
    assert sim.returncode != 0 and "same key as --token-key-file" in sim.stderr, (sim.returncode, sim.stderr)
    print("navchat-coordinator refuses --token-key-file; navchat-sim refuses one key as both keys")


def check_callers(stack, secrets):
    """The agents and the coordinator refuse unknown and wrong callers; the simulator knows everyone."""
    import grpc
    pb, rpc, apb, arpc = STUBS
    nav = arpc.NavigatorStub(grpc.insecure_channel(stack["navigator"]))
    guide = arpc.GuideStub(grpc.insecure_channel(stack["guide"]))
    coord = arpc.CoordinatorStub(grpc.insecure_channel(stack["coordinator"]))
    sim = rpc.SimulatorStub(grpc.insecure_channel(stack["simulator"]))

    def code(call, token):
        try:
            call(metadata=[("authorization", "Bearer " + token)])
            return grpc.StatusCode.OK, ""
        except grpc.RpcError as e:
            return e.code(), e.details()

    roll = lambda **kw: nav.Rollout(apb.RolloutRequest(session_id="x", target="plant", max_actions=1), timeout=10, **kw)
    answer = lambda **kw: guide.Answer(apb.AnswerRequest(session_id="x", target="plant", question="where?"), timeout=10, **kw)
    first = sim.ListEpisodes(pb.ListEpisodesRequest(split=stack["split"], page_size=1), timeout=10,
                             metadata=[("authorization", "Bearer " + secrets["evaluator"])]).episodes[0].episode_id
    play = lambda **kw: coord.PlayGame(apb.PlayGameRequest(episode_id=first), timeout=60, **kw)
    run = lambda **kw: coord.CreateRun(pb.CreateRunRequest(split=stack["split"]), timeout=10, **kw)
    scenes = lambda **kw: sim.ListScenes(pb.ListScenesRequest(), timeout=10, **kw)
    unknown = "not-a-credential-of-this-stack"
    for name, call in (("navigator Rollout", roll), ("guide Answer", answer), ("coordinator PlayGame", play),
                       ("simulator ListScenes", scenes)):
        c, msg = code(call, unknown)
        assert c == grpc.StatusCode.UNAUTHENTICATED and "unknown bearer token" in msg, (name, c, msg)
    for name, call, token in (("navigator Rollout", roll, "guide"), ("guide Answer", answer, "evaluator"),
                              ("coordinator PlayGame", play, "guide"), ("coordinator CreateRun", run, "navigator")):
        c, msg = code(call, secrets[token])
        assert c == grpc.StatusCode.PERMISSION_DENIED and "needs the" in msg, (name, token, c, msg)
    for token in ("navigator", "guide", "evaluator", "oracle", "admin"):
        c, msg = code(scenes, secrets[token])
        assert c == grpc.StatusCode.OK, f"the simulator refuses the {token} credential: {c} {msg}"
    c, msg = code(play, secrets["evaluator"])
    assert c == grpc.StatusCode.OK, (c, msg)
    c, msg = code(run, secrets["evaluator"])
    assert c == grpc.StatusCode.OK, (c, msg)
    print("the agent servers and the coordinator refuse unknown callers and wrong roles themselves; "
          "the simulator knows all five credentials")


def check_records(logs, sim_argv):
    """navchat up's simulator audits, keeps a score ledger and a token key, all in its log folder."""
    flags = {sim_argv[i]: sim_argv[i + 1] for i in range(1, len(sim_argv) - 1) if sim_argv[i].startswith("--")}
    for flag in ("--audit-log", "--score-ledger", "--token-key-file", "--game-token-key-file"):
        assert flag in flags, f"navchat up's simulator runs without {flag}: {sim_argv}"
        assert os.path.dirname(os.path.abspath(flags[flag])) == os.path.abspath(logs), f"{flag} {flags[flag]}: not in {logs}"
    for key in (flags["--token-key-file"], flags["--game-token-key-file"]):
        assert len(read(key)) >= 32 and stat.S_IMODE(os.stat(key).st_mode) == 0o600, key
    with open(flags["--audit-log"]) as f:
        events = [json.loads(line) for line in f]
    assert any(e.get("event") == "run" and e.get("evaluator") == "eval" for e in events), events
    claims = os.listdir(flags["--score-ledger"])
    assert any(c.startswith("runs-") for c in claims), claims
    print(f"navchat up: audit log ({len(events)} events), score ledger ({len(claims)} claims), token key in {logs}")


def stop(proc, sig, servers):
    """Stops the launcher with `sig`; it must stop every server it started."""
    proc.send_signal(sig)
    try:
        proc.wait(60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    left = []
    for program, (pid, _) in servers.items():
        for _ in range(50):
            if not os.path.exists(f"/proc/{pid}") or open(f"/proc/{pid}/stat").read().split()[2] == "Z":
                break
            time.sleep(0.1)
        else:
            left.append(program)
            os.kill(pid, signal.SIGKILL)
    assert not left, f"the launcher left {left} running"


def check_navchat_up(navchat, policy, tmp):
    logs = os.path.join(tmp, "up-" + policy)
    up = subprocess.Popen([navchat, "up", "--log-dir", logs, "--navigator-policy", policy, "--hidden-splits", "sample"],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    servers = {}
    try:
        stack = json.loads(up.stdout.readline())
        secrets = secrets_of(logs)
        servers = servers_of(up.pid)
        check_holdings(f"navchat up ({policy})", servers, secrets, policy)
        if policy == "random":
            check_game_tokens(f"navchat up ({policy})", dict(stack, split="sample"), servers, secrets)
            check_callers(dict(stack, split="sample"), secrets)
            check_records(logs, servers["navchat-sim"][1])
    finally:
        stop(up, signal.SIGINT, servers)


def check_up_sh(bin_dir, tmp):
    navchat = os.path.join(bin_dir, "clients", "navchat")
    world = os.path.join(tmp, "world")
    subprocess.run([navchat, "world", "generate", "--houses", "2", "--out", world], check=True, capture_output=True)
    logs = os.path.join(tmp, "up-sh")
    ports = {k: str(free_port()) for k in ("SIM_PORT", "NAV_PORT", "GUIDE_PORT", "COORD_PORT")}
    env = dict(os.environ, BUILD=bin_dir, LOGS=logs, **ports)
    up = subprocess.Popen(["bash", os.path.join(REPO, "deploy", "up.sh"), world, "teacher", "scripted"], env=env, cwd=tmp,
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    servers = {}
    try:
        for line in up.stdout:
            if line.startswith("evaluate with:"):
                break
        else:
            raise AssertionError(f"deploy/up.sh exited ({up.wait()}) before its stack served; see {logs}")
        secrets = secrets_of(logs)
        servers = servers_of(up.pid)
        check_holdings("deploy/up.sh (teacher)", servers, secrets, "teacher")
        at = lambda k: "127.0.0.1:" + ports[k]
        stack = {"simulator": at("SIM_PORT"), "navigator": at("NAV_PORT"), "guide": at("GUIDE_PORT"),
                 "coordinator": at("COORD_PORT"), "split": "val_seen"}
        check_game_tokens("deploy/up.sh (teacher)", stack, servers, secrets)
        check_callers(stack, secrets)
    finally:
        stop(up, signal.SIGTERM, servers)


STUBS = None
free_port = None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--proto-dir", required=True)
    a = ap.parse_args()
    global STUBS, free_port
    sys.path.insert(0, HERE)
    import navchat_py
    STUBS = navchat_py.build_stubs(a.proto_dir, agents=True)
    free_port = navchat_py.free_port
    bin_dir = os.path.abspath(a.bin)
    navchat = os.path.join(bin_dir, "clients", "navchat")
    failed = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, check in (("navchat up (random)", lambda: check_navchat_up(navchat, "random", tmp)),
                            ("navchat up (teacher)", lambda: check_navchat_up(navchat, "teacher", tmp)),
                            ("deploy/up.sh", lambda: check_up_sh(bin_dir, tmp)),
                            ("key flags", lambda: check_key_flags(bin_dir, tmp))):
            try:
                check()
            except AssertionError as e:  # each launcher is checked even when another fails
                print(f"FAIL {name}: {e}", flush=True)
                failed.append(name)
    if failed:
        print(f"least privilege: {len(failed)} of 4 checks fail: {failed}")
        return 1
    print("least privilege: every process of the 3 stacks holds only the secrets it needs; the keys' flags hold")
    return 0


if __name__ == "__main__":
    sys.exit(main())
