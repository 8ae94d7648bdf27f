"""A session exported from one navchat-sim process resumes on a second one that shares the signing
key, after the first is gone; a replica with another key refuses the token. Also checks that
--metrics-address serves Prometheus text. Python stubs from the .proto files alone.

usage: /usr/bin/python3 two_replica_resume_test.py --sim PATH --proto-dir DIR
"""
import os
import tempfile
import urllib.request

from navchat_py import Checks, Sim, setup

TOKEN = "replica-navigator-token"


def main():
    a, pb, rpc = setup()
    import grpc

    tmp = tempfile.mkdtemp(prefix="navchat_replicas_")
    key, other_key = os.path.join(tmp, "key"), os.path.join(tmp, "other-key")
    with open(key, "wb") as f:
        f.write(os.urandom(48))
    with open(other_key, "wb") as f:
        f.write(os.urandom(48))
    cred = ["--credential", "navigator:replica-user:" + TOKEN]
    md = [("authorization", "Bearer " + TOKEN)]
    checks = Checks()
    first = Sim(a.sim, "--token-key-file", key, "--metrics-address", "127.0.0.1:0", *cred)
    second = Sim(a.sim, "--token-key-file", key, *cred)
    foreign = Sim(a.sim, "--token-key-file", other_key, *cred)
    try:
        one = rpc.SimulatorStub(grpc.insecure_channel(first.address))
        episode = one.ListEpisodes(pb.ListEpisodesRequest(), metadata=md, timeout=10).episodes[0].episode_id
        obs = one.StartSession(pb.StartSessionRequest(episode_id=episode), metadata=md, timeout=10).observation
        for _ in range(7):
            action = pb.ACTION_FORWARD if obs.navigable else pb.ACTION_RIGHT
            obs = one.Act(pb.ActRequest(session_id=obs.session_id, action=action), metadata=md, timeout=10).observation
        token = one.ExportSession(pb.ExportSessionRequest(session_id=obs.session_id, close=True), metadata=md,
                                  timeout=10).token
        metrics = urllib.request.urlopen(first.info["metrics"], timeout=10).read().decode()
        checks.check('navchat_rpcs_total{method="Act",code="OK"} 7' in metrics and "navchat_sessions 0" in metrics,
                     "the first replica's /metrics counts 7 Acts and no session left")
        checks.check(first.stop() == 0, "the first replica stops")

        two = rpc.SimulatorStub(grpc.insecure_channel(second.address))
        resumed = two.ResumeSession(pb.ResumeSessionRequest(token=token), metadata=md, timeout=10).observation
        same = (resumed.viewpoint, resumed.heading, resumed.elevation, resumed.steps) == (
            obs.viewpoint, obs.heading, obs.elevation, obs.steps)
        checks.check(same, "the second replica resumes at %s, step %d" % (resumed.viewpoint, resumed.steps))
        after = two.Act(pb.ActRequest(session_id=resumed.session_id, action=pb.ACTION_STOP), metadata=md,
                        timeout=10).observation
        checks.check(after.stopped and after.steps == obs.steps + 1, "and plays on to stop")

        three = rpc.SimulatorStub(grpc.insecure_channel(foreign.address))
        try:
            three.ResumeSession(pb.ResumeSessionRequest(token=token), metadata=md, timeout=10)
            checks.check(False, "a replica with another key resumed the token")
        except grpc.RpcError as e:
            checks.check(e.code() == grpc.StatusCode.INVALID_ARGUMENT and "another key" in e.details(),
                         "a replica with another key refuses it: %s" % e.details())
    finally:
        for s in (first, second, foreign):
            s.stop()
    checks.finish()


if __name__ == "__main__":
    main()
