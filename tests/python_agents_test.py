"""PythonAgentsThroughCoordinator: Python agents served by the navchat package play through a coordinator
against `navchat up`'s simulator, on a hidden split.

python/examples/forward_navigator.py (the C++ `forward` rule in Python) and torch_navigator.py (PyTorch,
its greedy policy) each serve a Navigator; a navchat-coordinator plays them with navchat up's guide, its
credentials and navigator token. Every game of the hidden split val_unseen is scored — through an
evaluation run only (a game outside a run gets no score) — and walks exactly the trajectory the C++
forward navigator walks in navchat up's own coordinator. The torch navigator's log-probabilities reach the
record, and an N=2 game (sampled rollouts, branch choices) completes. scripted_guide.py serves a Guide
whose answers reach the game record. The services' errors surface as navchat.Error naming the RPC and
the field, the same field for the C++ and the Python navigator.

usage: /usr/bin/python3 python_agents_test.py --bin BUILD_DIR --examples python/examples
"""
import argparse
import json
import os
import socket
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import python_pkg_fixture as fx  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
ap.add_argument("--examples", required=True)
args = ap.parse_args()
fx.import_package(args.bin)
import navchat  # noqa: E402
from navchat import eval as pyeval  # noqa: E402
from navchat.v1 import agents_pb2 as apb  # noqa: E402

checks = fx.Checks()
tmp = fx.tmpdir("navchat_py_agents_")
NAVCHAT = fx.binary(args.bin, "navchat")
world = fx.generate_world(NAVCHAT, os.path.join(tmp, "world"))
servers = fx.Servers(tmp)
logs = os.path.join(tmp, "logs")
env = fx.python_env(args.bin)


def coordinator(name, sim, navigator, guide):
    # As navchat up's own: with the game-token key, so the agents are called with per-game tokens only.
    _, info = servers.start(name, [fx.binary(args.bin, "navchat-coordinator"), "--address", "127.0.0.1:0", "--sim", sim,
                                   "--navigator", navigator, "--guide", guide, "--navigator-token-file",
                                   os.path.join(logs, "navigator.token"), "--guide-name", "guide", "--credentials",
                                   creds, "--game-token-key-file", os.path.join(logs, "game-token-key"),
                                   "--shutdown-grace-seconds", "1"])
    return navchat.Coordinator(info["listening"], token_file=os.path.join(logs, "tokens.json"))


def trajectories(summary_dir):
    with open(os.path.join(summary_dir, "results_all.json")) as f:
        return {r["inst_idx"]: [p[0] for p in r["trajectory"]] for r in json.load(f)}


def expect_error(f, rpc, code, field):
    try:
        f()
    except navchat.Error as e:
        ok = e.rpc == rpc and e.code.name == code and e.field == field
        return ok, str(e)
    return False, "no error"


try:
    _, up = servers.start("up", [NAVCHAT, "up", "--data", world, "--navigator-policy", "forward", "--hidden-splits",
                                 "val_unseen,test", "--log-dir", logs])
    # the callers file navchat up gives its agents (hashed tokens), or, before it had one, its credentials
    creds = os.path.join(logs, "callers.json")
    if not os.path.exists(creds):
        creds = os.path.join(logs, "credentials.json")
    py_nav = {}
    for name in ("forward_navigator", "torch_navigator"):
        _, info = servers.start(name, [sys.executable, os.path.join(args.examples, name + ".py"), "--sim", up["simulator"],
                                       "--credentials", creds], env=env)
        py_nav[name] = info["listening"]
    _, ginfo = servers.start("scripted_guide", [sys.executable, os.path.join(args.examples, "scripted_guide.py"), "--sim",
                                                up["simulator"], "--token-file", os.path.join(logs, "guide.token"),
                                                "--credentials", creds], env=env)
    cpp = navchat.Coordinator(up["coordinator"], token_file=up["tokens"])
    ref_dir = os.path.join(tmp, "cpp")
    pyeval.evaluate(cpp, "val_unseen", ["all"], out_dir=ref_dir, progress=None)
    reference = trajectories(ref_dir)
    for name, addr in py_nav.items():
        coord = coordinator("coord-" + name, up["simulator"], addr, up["guide"])
        out = os.path.join(tmp, name)
        s = pyeval.evaluate(coord, "val_unseen", ["all"], out_dir=out, progress=None)
        c = s["conditions"][0]
        checks.check(c["games"] >= 3 and c["scored"] == c["games"] and c["failed"] == 0,
                     "%s: %d games of hidden val_unseen played through the coordinator, all scored in a run (GP %.2f)"
                     % (name, c["games"], c["goal_progress"]))
        checks.check(trajectories(out) == reference and s["navigator"] == "python:" + ("Forward" if name.startswith("forward") else "TorchNavigator"),
                     "%s: every game walks the C++ forward navigator's trajectory (%s)" % (name, s["navigator"]))
        ep = coord.list_episodes("val_unseen")[0].episode_id
        rec = coord.play_game(ep)
        checks.check(not rec.HasField("score") and "run" in rec.score_error,
                     "%s: outside a run the hidden split gives no score (%s)" % (name, rec.score_error[:70]))
        if name == "torch_navigator":
            rec = coord.play_game(ep, branches=2, seed=3)
            lps = [lp for b in rec.branch_choices for br in b.branches for lp in br.log_probs]
            checks.check(len(rec.branch_choices) > 0 and any(lp < 0 for lp in lps) and rec.end_reason in ("stopped", "max_actions"),
                         "torch_navigator: an N=2 game with sampled rollouts: %d branch choices, log-probabilities reach the record"
                         % len(rec.branch_choices))
            checks.check(navchat.health(addr) == "SERVING", "the Python navigator answers gRPC health checks: SERVING")
    # navchat up with your own navigator (--navigator): the stack's coordinator plays the Python navigator,
    # started after it with the stack's simulator and callers file, on per-game tokens.
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    logs2 = os.path.join(tmp, "logs-outside")
    _, up2 = servers.start("up-outside", [NAVCHAT, "up", "--data", world, "--navigator", "127.0.0.1:%d" % port,
                                          "--hidden-splits", "val_unseen,test", "--log-dir", logs2])
    servers.start("forward_navigator-outside", [sys.executable, os.path.join(args.examples, "forward_navigator.py"),
                                                "--address", "127.0.0.1:%d" % port, "--sim", up2["simulator"],
                                                "--credentials", os.path.join(logs2, "callers.json")], env=env)
    out = os.path.join(tmp, "outside")
    s = pyeval.evaluate(navchat.Coordinator(up2["coordinator"], token_file=up2["tokens"]), "val_unseen", ["all"],
                        out_dir=out, progress=None)
    c = s["conditions"][0]
    no_agent = not os.path.exists(os.path.join(logs2, "navigator.log"))
    checks.check(no_agent and c["games"] >= 3 and c["scored"] == c["games"] and c["failed"] == 0
                 and trajectories(out) == reference and s["navigator"] == "python:Forward",
                 "navchat up --navigator: its own coordinator plays the Python navigator on hidden val_unseen, every game "
                 "scored in a run and walking the C++ navigator's trajectory (%d games, %d scored, navigator %s, no "
                 "agent started: %s)" % (c["games"], c["scored"], s["navigator"], no_agent))

    gcoord = coordinator("coord-guide", up["simulator"], up["navigator"], ginfo["listening"])
    rec = gcoord.play_game(gcoord.list_episodes("val_seen")[0].episode_id)
    answers = [e.answer for e in rec.exchanges]
    checks.check(len(answers) > 0 and all(a.startswith(("go forward", "turn ", "you are there")) for a in answers)
                 and rec.agents.guide.policy == "python:NextStep",
                 "scripted_guide.py answers the C++ navigator's questions in the game: %r" % answers[:2])

    # Errors: named by RPC and field, alike for the C++ and the Python navigator.
    with open(up["tokens"]) as f:
        tokens = json.load(f)
    sim = navchat.Simulator(up["simulator"], tokens["navigator"])
    obs = sim.start(sim.list_episodes("val_seen")[0].episode_id)
    for who, addr in (("C++", up["navigator"]), ("Python", py_nav["forward_navigator"])):
        nav = navchat.NavigatorClient(addr, tokens["navigator"])
        ok, msg = expect_error(lambda: nav.rollout(session_id=obs.session_id, target="x", max_actions=0),
                               "Navigator.Rollout", "INVALID_ARGUMENT", "max_actions")
        checks.check(ok, "%s navigator: max_actions 0 -> %s" % (who, msg))
        ok, msg = expect_error(lambda: nav.rollout(session_id="", target="x", max_actions=1),
                               "Navigator.Rollout", "INVALID_ARGUMENT", "session_id")
        checks.check(ok, "%s navigator: empty session -> %s" % (who, msg))
        ok, msg = expect_error(lambda: nav.ask(session_id=obs.session_id, target="x", n=99), "Navigator.Ask",
                               "INVALID_ARGUMENT", "n")
        checks.check(ok, "%s navigator: Ask n 99 -> %s" % (who, msg))
        anon = navchat.NavigatorClient(addr, None)
        try:
            anon.rollout(session_id=obs.session_id, target="x", max_actions=1)
            checks.check(False, "%s navigator: a call without a credential was served" % who)
        except navchat.Error as e:
            checks.check(e.code.name == "UNAUTHENTICATED" and e.rpc == "Navigator.Rollout",
                         "%s navigator: no credential -> %s" % (who, e))
    other = navchat.NavigatorClient(py_nav["forward_navigator"], tokens["evaluator"])
    ok, msg = expect_error(lambda: other.rollout(session_id=obs.session_id, target="x", max_actions=1),
                           "Navigator.Rollout", "PERMISSION_DENIED", None)
    checks.check(ok, "Python navigator: an evaluator's Rollout is refused by role -> %s" % msg)
    ghost = navchat.NavigatorClient(py_nav["forward_navigator"], tokens["navigator"])
    try:
        ghost.rollout(session_id="no-such-session", target="x", max_actions=1)
        checks.check(False, "a rollout of an unknown session was served")
    except navchat.Error as e:
        checks.check(e.code.name == "NOT_FOUND" and "Rollout: simulator:" in e.details,
                     "the simulator's refusal passes through with its code: %s" % e)
    raw = apb.GameOptions(branches=9)
    ok, msg = expect_error(lambda: cpp.play_game("0", raw), "Coordinator.PlayGame", "INVALID_ARGUMENT", "options.branches")
    checks.check(ok, "coordinator: branches 9 -> %s" % msg)
    try:
        navchat.serve_navigator(object(), sim=up["simulator"])
        checks.check(False, "a policy without reset/act was served")
    except ValueError as e:
        checks.check("reset" in str(e), "serve_navigator refuses a policy without reset(): %s" % str(e)[:80])
finally:
    servers.stop()
checks.finish()
