"""Helpers for the Python end-to-end tests: stubs generated from the .proto files alone, and
navchat-sim processes on loopback."""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile


def build_stubs(proto_dir, agents=False):
    """Generates navchat.v1 Python modules with protoc + grpc_python_plugin; returns (pb, rpc), and
    with `agents` also the agents.proto modules (pb, rpc)."""
    out = tempfile.mkdtemp(prefix="navchat_py_")
    protos = [os.path.join(proto_dir, "navchat/v1", f) for f in ("simulator.proto", "session_token.proto", "agents.proto")]
    subprocess.run(["protoc", "-I", proto_dir, "--python_out", out, "--grpc_python_out", out,
                    "--plugin=protoc-gen-grpc_python=/usr/bin/grpc_python_plugin"] + protos, check=True)
    sys.path.insert(0, out)
    from navchat.v1 import simulator_pb2, simulator_pb2_grpc
    if agents:
        from navchat.v1 import agents_pb2, agents_pb2_grpc
        return simulator_pb2, simulator_pb2_grpc, agents_pb2, agents_pb2_grpc
    return simulator_pb2, simulator_pb2_grpc


def setup():
    """Parses --sim and --proto-dir; returns (args, simulator_pb2, simulator_pb2_grpc)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim", required=True, help="the navchat-sim binary")
    ap.add_argument("--proto-dir", required=True, help="the repository's proto/ folder")
    args = ap.parse_args()
    return (args, *build_stubs(args.proto_dir))


def stack_setup():
    """The preamble of the tests that run the whole stack (e2e, mtls, replicas): parses --bin (the build
    folder) and --proto-dir; returns (args, simulator_pb2, simulator_pb2_grpc, agents_pb2, agents_pb2_grpc)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True, help="the build folder")
    ap.add_argument("--proto-dir", required=True)
    args = ap.parse_args()
    return (args, *build_stubs(args.proto_dir, agents=True))


class Sim:
    """A navchat-sim process; `info` is the JSON line it prints once serving."""

    def __init__(self, binary, *args):
        self.proc = subprocess.Popen([binary, "--address", "127.0.0.1:0", "--shutdown-grace-seconds", "1", *args], stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("navchat-sim exited before serving (rc %s)" % self.proc.wait())
        self.info = json.loads(line)
        self.address = self.info["listening"]

    def stop(self):
        """SIGTERM; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=10)


class Checks:
    def __init__(self):
        self.passed = self.failed = 0

    def check(self, ok, what):
        print(("ok   " if ok else "FAIL ") + what)
        if ok:
            self.passed += 1
        else:
            self.failed += 1

    def finish(self):
        print("%d passed, %d failed" % (self.passed, self.failed))
        sys.exit(1 if self.failed else 0)


def free_port():
    """A port free on 127.0.0.1 now (for a server that must be named before it starts)."""
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def write_credentials(path, tokens):
    """The simulator's credentials file for the tests' four roles: tokens nav, guide, eval, oracle."""
    with open(path, "w") as f:
        json.dump({"credentials": [
            {"name": "coord", "role": "navigator", "token": tokens["nav"]},
            {"name": "guide", "role": "guide", "token": tokens["guide"], "trusted": True},
            {"name": "eval", "role": "evaluator", "token": tokens["eval"]},
            {"name": "oracle", "role": "guide", "token": tokens["oracle"], "oracle": True}]}, f)
    return path


class Servers:
    """navchat servers started from a test or benchmark, stopped together (SIGTERM, then SIGKILL)."""

    def __init__(self, log_dir, env=None):
        self.log_dir, self.env, self.procs = log_dir, env, []

    def start(self, binary, name, *a):
        """Starts `binary` with args `a`; returns (process, the JSON line it prints once serving)."""
        err = open(os.path.join(self.log_dir, name + ".log"), "a")
        proc = subprocess.Popen([binary, *a], stdout=subprocess.PIPE, stderr=err, text=True, env=self.env)
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("%s exited before serving (rc %s); see %s" % (name, proc.wait(), err.name))
        self.procs.append(proc)
        return proc, json.loads(line)

    def stop(self):
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
