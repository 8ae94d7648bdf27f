"""NavEnv's steps a second, vectorised over ActBatch, against bare gRPC calls, in one Python process.

A navchat-sim on loopback serves a generated world; for each round this measures, for SECONDS each:
  bare_act       - raw stub Act calls, one session, one action a call (the unbatched ceiling),
  bare_actbatch  - raw stub ActBatch calls of N sessions (the batched ceiling: request built once),
  vec_env        - navchat.env.VecNavEnv(n=N).step(): the package's request building, result checks
                   and auto-reset of finished episodes included,
  nav_env        - navchat.env.NavEnv.step() with no reward (one Act a step).
The actions turn left and right (sessions never end, so every step is one action); vec_env also runs a
policy that stops every 20 steps, to count resets. Printed: steps a second and each figure's ratio to
bare_actbatch of the same round (the goal of issue 32: vec_env >= 20,000 steps/s).

usage: /usr/bin/python3 bench/python_env.py [--bin build] [--n 256] [--seconds 3] [--rounds 3]
"""
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import python_pkg_fixture as fx  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--bin", default="build")
ap.add_argument("--n", type=int, default=256)
ap.add_argument("--seconds", type=float, default=3.0)
ap.add_argument("--rounds", type=int, default=3)
ap.add_argument("--keep-states", action="store_true", help="client-held states (signed state in every response)")
a = ap.parse_args()
fx.import_package(a.bin)
import navchat  # noqa: E402
from navchat.env import NavEnv, VecNavEnv  # noqa: E402
from navchat.v1 import simulator_pb2 as pb  # noqa: E402

tmp = fx.tmpdir("navchat_bench_pyenv_")
NAVCHAT = fx.binary(a.bin, "navchat")
world = fx.generate_world(NAVCHAT, os.path.join(tmp, "world"), houses=6, seed=3)
servers = fx.Servers(tmp)


def timed(step, seconds):
    n, t0 = 0, time.perf_counter()
    while True:
        n += step()
        t = time.perf_counter() - t0
        if t >= seconds:
            return n / t


try:
    _, info = servers.start("sim", [fx.binary(a.bin, "navchat-sim"), "--address", "127.0.0.1:0", "--data", world,
                                    "--credential", "navigator:nav:" + fx.TOKENS["nav"], "--max-sessions", "100000",
                                    "--max-sessions-per-credential", "100000", "--max-batch", str(max(256, a.n)),
                                    "--max-session-actions", "100000000"])
    sim = navchat.Simulator(info["listening"], fx.TOKENS["nav"], keep_states=a.keep_states)
    eps = sim.list_episodes("train")
    md = sim.md
    for r in range(a.rounds):
        row = {"round": r, "n": a.n, "keep_states": a.keep_states}
        one = sim.start(eps[0].episode_id).session_id
        flip = [0]

        def bare_act():
            flip[0] ^= 1
            sim.stub.Act(pb.ActRequest(session_id=one, action=1 + flip[0]), metadata=md, timeout=10)
            return 1
        row["bare_act"] = timed(bare_act, a.seconds)
        ids = [sim.start(eps[i % len(eps)].episode_id).session_id for i in range(a.n)]
        reqs = [pb.ActBatchRequest(acts=[pb.ActRequest(session_id=s, action=act) for s in ids]) for act in (1, 2)]

        def bare_batch():
            flip[0] ^= 1
            sim.stub.ActBatch(reqs[flip[0]], metadata=md, timeout=10)
            return a.n
        row["bare_actbatch"] = timed(bare_batch, a.seconds)
        sim.close(ids + [one])
        venv = VecNavEnv(sim, a.n, split="train", max_steps=10 ** 9)
        venv.reset()
        turns = [[0] * a.n, [1] * a.n]

        def vec_step():
            flip[0] ^= 1
            venv.step(turns[flip[0]])
            return a.n
        row["vec_env"] = timed(vec_step, a.seconds)
        venv.close()
        venv = VecNavEnv(sim, a.n, split="train")
        venv.reset()
        count, resets = [0], [0]
        stops = ["stop"] * a.n

        def vec_stopping():
            count[0] += 1
            _, _, term, _, _ = venv.step(stops if count[0] % 20 == 0 else turns[count[0] % 2])
            resets[0] += sum(term)
            return a.n
        row["vec_env_with_resets"] = timed(vec_stopping, a.seconds)
        row["episodes_reset"] = resets[0]
        venv.close()
        env = NavEnv(sim, split="train", reward=None, max_steps=10 ** 9)
        env.reset()

        def env_step():
            flip[0] ^= 1
            env.step(flip[0])
            return 1
        row["nav_env"] = timed(env_step, a.seconds)
        env.close()
        base = row["bare_actbatch"]
        for k in ("bare_act", "bare_actbatch", "vec_env", "vec_env_with_resets", "nav_env"):
            row[k] = round(row[k])
            row[k + "_ratio"] = round(row[k] / base, 3)
        print(json.dumps(row), flush=True)
finally:
    servers.stop()
