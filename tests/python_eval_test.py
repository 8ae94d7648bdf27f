"""PythonEvalByteForByte: `python -m navchat eval` writes navchat eval's files byte for byte.

`navchat up` serves a generated world (val_unseen hidden) with the C++ random navigator and scripted
guide; `navchat eval` and `python -m navchat eval` evaluate the same split through its coordinator with
the same flags (three conditions at N=1, then N=2 with sampled rollouts). results_*.json, gps_*.csv,
summary.json, gp_per_question.png and the printed table must be identical; games.jsonl too, once the
fields that differ between any two runs by nature (session ids, signed states and run ids) are masked.
And the Python writer turns each of the C++ run's game records into the C++ run's line exactly.

usage: /usr/bin/python3 python_eval_test.py --bin BUILD_DIR
"""
import argparse
import json
import os
import re
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import python_pkg_fixture as fx  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
args = ap.parse_args()
fx.import_package(args.bin)
from google.protobuf import json_format  # noqa: E402

from navchat import eval as pyeval  # noqa: E402
from navchat.coordinator import history_of  # noqa: E402
from navchat.v1 import agents_pb2 as apb  # noqa: E402

checks = fx.Checks()
tmp = fx.tmpdir("navchat_py_eval_")
NAVCHAT = fx.binary(args.bin, "navchat")
world = fx.generate_world(NAVCHAT, os.path.join(tmp, "world"))
servers = fx.Servers(tmp)
# What differs between two runs of the same games: ids, signed states, and how many of a branched step's
# rollouts happened to be in flight at once (BranchChoice.concurrent: timing, not the game).
MASK = re.compile(r'"(session_id|state|run_id)":"[^"]*"|"concurrent":\d+')


def read(path):
    with open(path, "rb") as f:
        return f.read()


try:
    _, up = servers.start("up", [NAVCHAT, "up", "--data", world, "--navigator-policy", "random", "--hidden-splits",
                                 "val_unseen,test", "--log-dir", os.path.join(tmp, "logs")])
    for case, flags in (("n1", ["--history", "target,last-qa,all"]),
                        ("n2", ["--history", "all", "--branches", "2", "--seed", "5"])):
        common = ["--coordinator", up["coordinator"], "--token-file", up["tokens"], "--split", "val_unseen",
                  "--references", os.path.join(world, "cvdn", "val_unseen.json"), "--quiet", *flags]
        cpp_out, py_out = os.path.join(tmp, case + "-cpp"), os.path.join(tmp, case + "-py")
        c = subprocess.run([NAVCHAT, "eval", *common, "--out", cpp_out], capture_output=True, text=True)
        p = subprocess.run([sys.executable, "-m", "navchat", "eval", *common, "--out", py_out], capture_output=True,
                           text=True, env=fx.python_env(args.bin))
        checks.check(c.returncode == 0 and p.returncode == 0,
                     "%s: navchat eval and python -m navchat eval exit 0 (%d, %d) %s" % (case, c.returncode, p.returncode,
                                                                                      (c.stderr + p.stderr)[-300:]))
        names = sorted(os.listdir(cpp_out))
        checks.check(names == sorted(os.listdir(py_out)), "%s: the same files: %s" % (case, ", ".join(names)))
        for name in names:
            if name == "games.jsonl":
                continue
            a, b = read(os.path.join(cpp_out, name)), read(os.path.join(py_out, name))
            checks.check(a == b, "%s: %s byte for byte (%d bytes)" % (case, name, len(a)))
        ga, gb = read(os.path.join(cpp_out, "games.jsonl")).decode(), read(os.path.join(py_out, "games.jsonl")).decode()
        checks.check(MASK.sub("", ga) == MASK.sub("", gb) and len(ga.splitlines()) > 3,
                     "%s: games.jsonl the same but for session ids, states, run ids and rollouts in flight (%d games)" % (case, len(ga.splitlines())))
        same = True
        for line in ga.splitlines():
            j = json.loads(line)
            r = apb.GameRecord()
            json_format.ParseDict(j["record"], r)
            same &= pyeval.game_log_line(history_of(j["history"]), j["episode_id"], r) == line
        checks.check(same, "%s: the Python writer turns each C++ record back into its exact line" % case)
        table = lambda out: out[:out.find(" games played")].rsplit("\n", 1)[0]  # noqa: E731
        checks.check(table(c.stdout) == table(p.stdout) and "QA_{1:i-1}" in p.stdout, "%s: the same table" % case)
        summary = json.loads(read(os.path.join(py_out, "summary.json")))
        checks.check(all(cond["scored"] == cond["games"] > 0 for cond in summary["conditions"]),
                     "%s: every game of the hidden split scored, through a run" % case)
    bad = subprocess.run([sys.executable, "-m", "navchat", "eval", "--coordinator", up["coordinator"], "--token-file",
                          up["tokens"], "--branches", "9", "--out", os.path.join(tmp, "bad")], capture_output=True,
                         text=True, env=fx.python_env(args.bin))
    checks.check(bad.returncode == 1 and "options.branches: 9, expected 1..4" in bad.stderr,
                 "a bad flag is refused naming it: " + bad.stderr.strip()[:80])
finally:
    servers.stop()
checks.finish()
