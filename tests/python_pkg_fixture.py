"""Fixtures of the navchat Python package's tests and benchmarks: a generated world, navchat servers on
loopback (stopped together), and the package itself, imported from the build tree (PYTHONPATH, as
ctest sets it) or from build/python."""
import json
import os
import signal
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def import_package(bin_dir):
    """Makes `import navchat` find the build tree's package (bin_dir/python) unless PYTHONPATH has one."""
    try:
        import navchat  # noqa: F401
    except ImportError:
        sys.path.insert(0, os.path.join(bin_dir, "python"))
        import navchat  # noqa: F401


class Checks:
    """ok/FAIL lines and the closing 'N passed, N failed' line; exit 1 on any failure."""

    def __init__(self):
        self.passed = self.failed = 0

    def check(self, ok, what):
        print(("ok   " if ok else "FAIL ") + what, flush=True)
        if ok:
            self.passed += 1
        else:
            self.failed += 1
        return ok

    def finish(self):
        print("%d passed, %d failed" % (self.passed, self.failed))
        sys.exit(1 if self.failed else 0)


TOKENS = {"nav": "nav-" + "n" * 24, "nav2": "nav2-" + "m" * 24, "guide": "guide-" + "g" * 24,
          "eval": "eval-" + "e" * 24, "admin": "admin-" + "a" * 24}


def write_credentials(path):
    with open(path, "w") as f:
        json.dump({"credentials": [
            {"name": "nav", "role": "navigator", "token": TOKENS["nav"]},
            {"name": "other", "role": "navigator", "token": TOKENS["nav2"]},
            {"name": "guide", "role": "guide", "token": TOKENS["guide"], "trusted": True},
            {"name": "eval", "role": "evaluator", "token": TOKENS["eval"]},
            {"name": "root", "role": "admin", "token": TOKENS["admin"]}]}, f)
    return path


class Servers:
    """Processes started by a test, each printing its JSON 'listening' line first; stop() ends them all."""

    def __init__(self, log_dir):
        self.log_dir, self.procs = log_dir, []

    def start(self, name, argv, env=None):
        err = open(os.path.join(self.log_dir, name + ".log"), "a")
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, text=True, env=env)
        self.procs.append(proc)
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("%s exited before serving (rc %s); see %s" % (name, proc.wait(), err.name))
        return proc, json.loads(line)

    def stop(self):
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT if proc.args[1:2] == ["up"] else signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def generate_world(navchat, out, houses=6, seed=3):
    subprocess.run([navchat, "world", "generate", "--houses", str(houses), "--seed", str(seed), "--out", out],
                   check=True, capture_output=True)
    return out


def tmpdir(prefix):
    return tempfile.mkdtemp(prefix=prefix)


def python_env(bin_dir):
    """The environment for a Python child that imports the package (PYTHONPATH as ctest's, else the build tree's)."""
    env = dict(os.environ)
    if "PYTHONPATH" not in env:
        env["PYTHONPATH"] = os.path.join(bin_dir, "python")
    return env


def binary(bin_dir, name):
    """A navchat binary in a build tree (server/, agents/, clients/) or a flat folder of them."""
    for sub in ("server", "agents", "clients", ""):
        p = os.path.join(bin_dir, sub, name)
        if os.path.exists(p):
            return p
    raise FileNotFoundError("%s: not in %s (server/, agents/, clients/ or itself)" % (name, bin_dir))
