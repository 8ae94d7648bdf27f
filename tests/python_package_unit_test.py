"""PythonPackageUnit: the navchat package's pieces that need no server.

nlohmann's number form (Grisu2, ported) on numbers where it differs from Python's repr, and its cached
powers against the installed header; protobuf-JSON as nlohmann reads it back (an integral double is an
integer, 64-bit integers are strings, default fields absent); field names parsed from the services'
messages; actions and game options refused naming what is wrong; the BLEU tokeniser.

usage: /usr/bin/python3 python_package_unit_test.py   (PYTHONPATH: the build tree's python/)
"""
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import python_pkg_fixture as fx  # noqa: E402

fx.import_package(os.path.join(fx.ROOT, "build"))
import navchat  # noqa: E402
from navchat import _bleu, _nljson  # noqa: E402
from navchat.errors import field_of  # noqa: E402
from navchat.v1 import agents_pb2 as apb  # noqa: E402
from navchat.v1 import simulator_pb2 as pb  # noqa: E402

checks = fx.Checks()

# Values printed by nlohmann::json 3.11 (json(x).dump()), where most differ from repr().
for x, text in ((1e15, "1e+15"), (1000.0, "1000.0"), (0.0, "0.0"), (-0.0, "-0.0"), (1e-5, "1e-05"),
                (123456789.0, "123456789.0"), (0.1, "0.1"), (1.5e300, "1.5e+300"), (5e-324, "5e-324"),
                (2.0943951023931953, "2.0943951023931953"), (float("nan"), "null"), (1e-4, "0.0001")):
    checks.check(_nljson.format_double(x) == text, "nlohmann form of %r is %s (got %s)" % (x, text, _nljson.format_double(x)))
header = "/usr/include/nlohmann/detail/conversions/to_chars.hpp"
if os.path.exists(header):
    table = [(int(f, 16), int(e), int(k)) for f, e, k in
             re.findall(r"\{\s*0x([0-9A-F]+),\s*(-?\d+),\s*(-?\d+)\s*\}", open(header).read())]
    checks.check(table == _nljson._POWERS, "the 79 cached powers equal nlohmann's table (%d read)" % len(table))
obs = pb.Observation(session_id="s", heading=3.0, elevation=-0.5235987755982988, steps=2,
                     navigable=[pb.NavigableViewpoint(viewpoint="v", rel_heading=0.1, distance=2.5)])
checks.check(_nljson.dumps(_nljson.proto_json(obs)) ==
             '{"elevation":-0.5235987755982988,"heading":3,"navigable":[{"distance":2.5,"rel_heading":0.1,'
             '"viewpoint":"v"}],"session_id":"s","steps":2}',
             "an Observation as C++ protobuf JSON read back by nlohmann: " + _nljson.dumps(_nljson.proto_json(obs)))
o = apb.GameOptions(seed=7, rule=apb.BRANCH_RULE_PROGRESS)
checks.check(_nljson.dumps(_nljson.proto_json(o)) == '{"rule":"BRANCH_RULE_PROGRESS","seed":"7"}',
             "uint64 as a string, enums by name, defaults absent")
checks.check(_nljson.dumps({"b": [1, {}], "a": "x\ny\u0001"}, indent=2) ==
             '{\n  "a": "x\\ny\\u0001",\n  "b": [\n    1,\n    {}\n  ]\n}', "dump(2): sorted keys, nlohmann's escapes")

for message, field in (("Rollout: max_actions = 0, expected 1..80", "max_actions"),
                       ("PlayGame: options.branches: 9, expected 1..4", "options.branches"),
                       ("Rollout: dialogue[3].message: 2001 bytes, at most 2000", "dialogue[3].message"),
                       ("Rollout: simulator: session 'x' not found", None),
                       ("count: 0, expected 1..64", "count")):
    checks.check(field_of(message) == field, "field of %r: %s" % (message, field))

for bad, what in ((0, "0, expected 1..6"), ("jump", "'jump', expected one of left"), (True, "is not an action")):
    try:
        navchat.action_of(bad, "act")
        checks.check(False, "action %r accepted" % (bad,))
    except ValueError as e:
        checks.check(what in str(e) and str(e).startswith("act"), "action %r refused: %s" % (bad, e))
checks.check([navchat.action_of(a) for a in ("left", "ACTION_STOP", 5)] == [1, 6, 5], "actions by name, proto name, number")
for kw, what in (({"branches": 5}, "options.branches: 5, expected 1..4"), ({"rule": "best"}, "rule 'best'"),
                 ({"rollouts": 5}, "options.rollouts: 5"), ({"temperature": 11}, "options.temperature")):
    try:
        navchat.game_options(**kw)
        checks.check(False, "game_options(%s) accepted" % kw)
    except ValueError as e:
        checks.check(what in str(e), "game_options(%s) refused: %s" % (kw, e))
g = navchat.game_options()
checks.check((g.branches, g.rollouts, g.ask_every, g.max_actions, g.temperature, g.seed) == (1, 1, 4, 80, 0.6, 1),
             "game_options() fills navchat eval's defaults")

checks.check(_bleu.split_sentence("Go LEFT?! then... up_stairs") == [b"go", b"left", b"?", b"!", b"then", b"...", b"up_stairs"],
             "CVDN tokenisation: %s" % _bleu.split_sentence("Go LEFT?! then... up_stairs"))
checks.check(abs(_bleu.corpus_bleu([[b"a", b"b"]], [[[b"a", b"b"]]]) - 1.0) < 1e-12
             and _bleu.corpus_bleu([[b"x"]], [[[b"a", b"b"]]]) < 0.5, "BLEU of an exact match is 1, of a miss small")
try:
    navchat.Simulator("nohostport", "t")
    checks.check(False, "an address without a port was accepted")
except ValueError as e:
    checks.check("HOST:PORT" in str(e), "a bad address is refused: %s" % e)
checks.finish()
