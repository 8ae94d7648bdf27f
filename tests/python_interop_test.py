"""Interoperability: a Python client built at test time from the .proto files alone plays an episode
against a real navchat-sim process and is refused the planner view with a navigator credential.

usage: /usr/bin/python3 python_interop_test.py --sim PATH --proto-dir DIR
"""

from navchat_py import Checks, Sim, setup


def main():
    a, pb, rpc = setup()
    import grpc

    checks = Checks()
    sim = Sim(a.sim, "--credential", "navigator:py:py-navigator-token")
    try:
        stub = rpc.SimulatorStub(grpc.insecure_channel(sim.address))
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
        checks.check(obs.stopped and obs.steps == 21, "played 20 actions and stop from Python")
        try:
            stub.PlannerView(pb.PlannerViewRequest(session_id=obs.session_id), metadata=md, timeout=10)
            checks.check(False, "planner view was served to a navigator")
        except grpc.RpcError as e:
            checks.check(e.code() == grpc.StatusCode.PERMISSION_DENIED and "guide" in e.details(),
                         "planner view refused: %s %s" % (e.code(), e.details()))
    finally:
        rc = sim.stop()
    checks.check(rc == 0, "navchat-sim exits 0 on SIGTERM")
    checks.finish()


if __name__ == "__main__":
    main()
