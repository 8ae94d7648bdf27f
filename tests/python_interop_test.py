"""Interoperability: a Python client built at test time from the .proto files alone plays an episode
against a real navchat-sim process and is refused the planner view with a navigator credential.

usage: /usr/bin/python3 python_interop_test.py --sim PATH --proto-dir DIR
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim", required=True)
    ap.add_argument("--proto-dir", required=True)
    a = ap.parse_args()
    out = tempfile.mkdtemp(prefix="navchat_py_")
    subprocess.run(["protoc", "-I", a.proto_dir, "--python_out", out, "--grpc_python_out", out,
                    "--plugin=protoc-gen-grpc_python=/usr/bin/grpc_python_plugin",
                    os.path.join(a.proto_dir, "navchat/v1/simulator.proto")], check=True)
    sys.path.insert(0, out)
    import grpc
    from navchat.v1 import simulator_pb2 as pb, simulator_pb2_grpc as rpc

    sim = subprocess.Popen([a.sim, "--address", "127.0.0.1:0", "--credential", "navigator:py:py-navigator-token"],
                           stdout=subprocess.PIPE, text=True)
    failures = 0
    try:
        address = json.loads(sim.stdout.readline())["listening"]
        stub = rpc.SimulatorStub(grpc.insecure_channel(address))
        md = [("authorization", "Bearer py-navigator-token")]
        episodes = stub.ListEpisodes(pb.ListEpisodesRequest(), metadata=md, timeout=10).episodes
        obs = stub.StartSession(pb.StartSessionRequest(episode_id=episodes[0].episode_id), metadata=md,
                                timeout=10).observation
        steps = 0
        while steps < 20:
            action = pb.ACTION_FORWARD if obs.navigable else pb.ACTION_RIGHT
            obs = stub.Act(pb.ActRequest(session_id=obs.session_id, action=action), metadata=md, timeout=10).observation
            steps += 1
        obs = stub.Act(pb.ActRequest(session_id=obs.session_id, action=pb.ACTION_STOP), metadata=md,
                       timeout=10).observation
        ok = obs.stopped and obs.steps == 21
        print(("ok   " if ok else "FAIL ") + "played 20 actions and stop from Python")
        failures += not ok
        try:
            stub.PlannerView(pb.PlannerViewRequest(session_id=obs.session_id), metadata=md, timeout=10)
            print("FAIL planner view was served to a navigator")
            failures += 1
        except grpc.RpcError as e:
            ok = e.code() == grpc.StatusCode.PERMISSION_DENIED and "guide" in e.details()
            print(("ok   " if ok else "FAIL ") + "planner view refused: %s %s" % (e.code(), e.details()))
            failures += not ok
    finally:
        sim.send_signal(signal.SIGTERM)
        rc = sim.wait(timeout=10)
    ok = rc == 0
    print(("ok   " if ok else "FAIL ") + "navchat-sim exits 0 on SIGTERM")
    failures += not ok
    print("%d passed, %d failed" % (3 - failures, failures))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
