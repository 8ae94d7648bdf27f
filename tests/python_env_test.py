"""PythonNavEnv: navchat.env.NavEnv's episodes equal the C++ simulator's for the same actions.

A NavEnv over a real navchat-sim on loopback plays seeded random actions through val_seen's episodes;
`navchat walk` (the C++ simulator in-process) replays each episode's actions from its start and must
print the same viewpoint, heading, elevation, view index and navigable viewpoints at every step, and
`navchat score` of the episodes' trajectories must give the goal progress the rewards add up to. The
vectorised form (ActBatch) plays the same actions and ends in the same places. On the hidden split the
reward is 0.0 and says why, and a run scores once at the end. Bad input is refused naming what.

usage: /usr/bin/python3 python_env_test.py --bin BUILD_DIR
"""
import argparse
import json
import os
import random
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import python_pkg_fixture as fx  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
args = ap.parse_args()
fx.import_package(args.bin)
import navchat  # noqa: E402
from navchat.env import NavEnv, VecNavEnv, observation_dict  # noqa: E402

checks = fx.Checks()
tmp = fx.tmpdir("navchat_py_env_")
NAVCHAT = fx.binary(args.bin, "navchat")
world = fx.generate_world(NAVCHAT, os.path.join(tmp, "world"))
creds = fx.write_credentials(os.path.join(tmp, "creds.json"))
servers = fx.Servers(tmp)
T = fx.TOKENS


def walk(scan, viewpoint, heading, actions):
    r = subprocess.run([NAVCHAT, "walk", "--data", world, "--scan", scan, "--viewpoint", viewpoint, "--heading",
                        repr(heading), "--actions", ",".join(actions)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError("navchat walk: " + r.stderr)
    return [json.loads(x) for x in r.stdout.splitlines()]


def same_state(o, w):
    return (o.viewpoint == w["viewpoint"] and abs(o.heading - w["heading"]) < 1e-9
            and abs(o.elevation - w["elevation"]) < 1e-9 and o.view_index == w["view_index"]
            and [n.viewpoint for n in o.navigable] == w["navigable"] and o.stopped == w["stopped"])


try:
    _, info = servers.start("sim", [fx.binary(args.bin, "navchat-sim"), "--address", "127.0.0.1:0", "--data", world,
                                    "--credentials", creds, "--hidden-splits", "val_unseen,test",
                                    "--shutdown-grace-seconds", "1"])
    addr = info["listening"]
    sim = navchat.Simulator(addr, T["nav"])
    scorer = navchat.Simulator(addr, T["eval"], role="evaluator")
    env = NavEnv(sim, split="val_seen", scorer=scorer)
    rng = random.Random(7)
    episodes = env.episodes.list
    all_same, steps_total, results, returns = True, 0, [], {}
    for ep in episodes:
        obs, info = env.reset()
        assert info["episode"].episode_id == ep.episode_id
        taken, trajectory, ret, first = [], [[obs.viewpoint, obs.heading, obs.elevation]], 0.0, obs
        for k in range(30):
            legal = [1, 0] + ([4] if obs.navigable else []) + ([2] if obs.elevation < 0.5 else [])
            a = rng.choice(legal) if k < 29 else 5
            obs, reward, terminated, truncated, info = env.step(a)
            taken.append(navchat.ACTIONS[a])
            trajectory.append([obs.viewpoint, obs.heading, obs.elevation])
            ret += reward
            steps_total += 1
            if terminated or truncated:
                break
        w = walk(first.scan, first.viewpoint, first.heading, taken)
        all_same &= same_state(first, w[0])
        # replay on the C++ side: every step's state, compared with what NavEnv returned
        sim2 = navchat.Simulator(addr, T["nav"])
        o = sim2.start(ep.episode_id)
        for k, a in enumerate(taken):
            o = sim2.act(o.session_id, a)
            all_same &= same_state(o, w[k + 1])
        all_same &= [list(x) for x in trajectory] == [[x["viewpoint"], x["heading"], x["elevation"]] for x in w]
        results.append({"inst_idx": ep.episode_id, "trajectory": trajectory})
        returns[ep.episode_id] = ret
    checks.check(all_same and len(episodes) >= 3,
                 "NavEnv's %d episodes (%d steps) match navchat walk at every step: viewpoint, heading, elevation, view, navigable"
                 % (len(episodes), steps_total))
    res = os.path.join(tmp, "results.json")
    with open(res, "w") as f:
        json.dump(results, f)
    sc = subprocess.run([NAVCHAT, "score", "--data", world, "--episodes", os.path.join(world, "cvdn", "val_seen.json"),
                         "--results", res], capture_output=True, text=True)
    items = [json.loads(x) for x in sc.stdout.splitlines() if x.startswith("{") and '"inst_idx"' in x]
    gp = {str(i["inst_idx"]): i["goal_progress"] for i in items}
    checks.check(len(gp) == len(episodes) and all(abs(gp[k] - returns[k]) < 1e-6 for k in returns),
                 "each episode's summed rewards equal navchat score's goal progress of its trajectory (%s)"
                 % ", ".join("%.3f/%.3f" % (returns[k], gp.get(k, float("nan"))) for k in sorted(returns)))
    checks.check(any(abs(v) > 1e-9 for v in returns.values()), "some rewards are not zero (the check can fail)")

    # The vectorised form: the same actions through ActBatch end where NavEnv's did.
    venv = VecNavEnv(sim, len(episodes), episodes=episodes)
    vobs, _ = venv.reset()
    finals = {}
    seqs = []
    rng = random.Random(7)
    for ep in episodes:  # the same draw as above
        o = sim.start(ep.episode_id)
        seq = []
        for k in range(30):
            legal = [1, 0] + ([4] if o.navigable else []) + ([2] if o.elevation < 0.5 else [])
            a = rng.choice(legal) if k < 29 else 5
            o = sim.act(o.session_id, navchat.ACTIONS[a])
            seq.append(a)
            if o.stopped:
                break
        seqs.append(seq)
    done = [False] * len(episodes)
    for k in range(max(len(s) for s in seqs)):
        acts = [s[k] if k < len(s) else 0 for s in seqs]
        vobs, rew, term, trunc, infos = venv.step(acts)
        for i, s in enumerate(seqs):
            if k == len(s) - 1 and not done[i]:
                finals[i] = infos[i].get("final")
                done[i] = True
    checks.check(all(finals.get(i) is not None and finals[i].viewpoint == results[i]["trajectory"][-1][0]
                     for i in range(len(episodes))),
                 "VecNavEnv (ActBatch) with the same actions ends each episode where NavEnv did, and auto-resets")
    venv.close()

    # Hidden split: no reward, said so; through a run the score comes once, at the end.
    henv = NavEnv(sim, split="val_unseen", scorer=scorer)
    henv.reset()
    _, r, _, _, hinfo = henv.step("left")
    checks.check(r == 0.0 and "hidden" in hinfo.get("reward", ""), "hidden split: reward 0.0 and info says why (%s)"
                 % hinfo.get("reward", "")[:50])
    run = scorer.create_run("val_unseen")
    renv = NavEnv(sim, split="val_unseen", scorer=scorer, run=run)
    renv.reset()
    rewards, info = [], {}
    for a in ["forward", "left", "forward", "stop"]:
        o, r, term, trunc, info = renv.step(a if a != "forward" or renv.obs.navigable else "right")
        rewards.append(r)
    checks.check(term and all(x == 0.0 for x in rewards) and "score" in info and info["score"].ceiling > 0,
                 "hidden split in a run: rewards 0.0, the one score at the end (GP %.3f)" % info["score"].goal_progress
                 if "score" in info else "hidden split in a run: no score at the end: %s" % info)

    # Bad input: named.
    def refused(f, *what):
        try:
            f()
        except (ValueError, navchat.Error) as e:
            return all(w in str(e) for w in what), str(e)
        return False, "accepted"
    env.reset()
    for ok_msg in [refused(lambda: env.step(9), "NavEnv.step", "action 9", "0..5"),
                   refused(lambda: env.step("jump"), "NavEnv.step", "'jump'", "forward"),
                   refused(lambda: env.reset(options={"episode_id": "nope"}), "episode_id 'nope'"),
                   refused(lambda: venv.step([0]), "VecNavEnv.step", "1 actions for")]:
        checks.check(ok_msg[0], "refused, naming what: " + ok_msg[1][:90])
    # An action the simulator refuses: the Error names the RPC, code and field.
    env.reset()
    o = env.obs
    for _ in range(12):
        if not o.navigable:
            break
        o, *_ = env.step("left")
    if not o.navigable:
        ok, msg = refused(lambda: env.step("forward"), "Simulator.Act", "INVALID_ARGUMENT")
        checks.check(ok, "forward with nothing in view: " + msg[:100])
    else:
        checks.check(True, "(every view had something to go forward to; the forward-refusal check was skipped)")
    try:
        sim.act_batch([(env.session, "left"), ("no-such-session", "left")])
        checks.check(False, "ActBatch with an unknown session raised nothing")
    except navchat.Error as e:
        checks.check(e.rpc == "Simulator.ActBatch" and e.item == 1 and e.code.name == "NOT_FOUND",
                     "ActBatch: the refused item is named: %s" % e)
finally:
    servers.stop()
checks.finish()
