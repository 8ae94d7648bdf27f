#!/usr/bin/env python3
"""The HTTP ports as an attacker meets them, through real sockets: `navchat human web` over `navchat up`,
and a navchat-sim's --metrics-address. Each check is a regression test for a finding of issue #30, named
after it (SecurityRegression.*): chunked bodies read whole before any check, slow bodies and long polls
blocking the port for everyone, wrongly typed JSON answered 500 with the exception's text, a move
number that wrapped, U+202E surviving text cleaning, the missing frame/referrer headers and Host check,
and an abandoned game's record that lost the moves its score counted.

Usage: http_security_test.py --bin BUILD_DIR
"""
import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from navchat_py import Checks, Servers  # noqa: E402


def rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def raw(port, data, timeout=10.0, host="127.0.0.1"):
    """Sends `data` on a new connection; returns what comes back until the server closes."""
    with socket.create_connection((host, port), timeout=timeout) as s:
        s.sendall(data)
        out = b""
        try:
            while True:
                chunk = s.recv(65536)
                if not chunk:
                    break
                out += chunk
        except socket.timeout:
            pass
    return out.decode("utf-8", "replace")


def request(port, method, path, body=None, headers=None, timeout=10.0):
    """One HTTP/1.1 request; returns (status, headers dict lower-cased, body text)."""
    h = {"Host": "127.0.0.1:%d" % port}
    h.update(headers or {})
    data = b"" if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    if body is not None:
        h["Content-Length"] = str(len(data))
        h.setdefault("Content-Type", "application/json")
    head = "%s %s HTTP/1.1\r\n%s\r\n" % (method, path, "".join("%s: %s\r\n" % kv for kv in h.items()))
    text = raw(port, head.encode() + data, timeout)
    if not text:
        return 0, {}, ""
    head_text, _, rest = text.partition("\r\n\r\n")
    lines = head_text.split("\r\n")
    status = int(lines[0].split()[1])
    hdrs = {}
    for line in lines[1:]:
        k, _, v = line.partition(":")
        hdrs[k.strip().lower()] = v.strip()
    return status, hdrs, rest


def chunked_flood(port, path, total_bytes):
    """POSTs a chunked body of `total_bytes` (4 KiB chunks); returns (bytes the server took before it
    closed, its answer)."""
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.sendall(("POST %s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nTransfer-Encoding: chunked\r\n\r\n" % (path, port)).encode())
    chunk = b"1000\r\n" + b"x" * 4096 + b"\r\n"
    sent = 0
    try:
        while sent < total_bytes:
            s.sendall(chunk)
            sent += len(chunk)
    except OSError:
        pass
    answer = b""
    try:
        while True:
            got = s.recv(65536)
            if not got:
                break
            answer += got
    except OSError:
        pass
    s.close()
    return sent, answer.decode("utf-8", "replace")


def slow_bodies(port, n):
    """`n` connections that announce a 1,000-byte body and send 2 bytes of it; returns the sockets."""
    out = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", port), timeout=30)
        s.sendall(("POST /api/act?seat=x HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Length: 1000\r\n\r\nab" % port).encode())
        out.append(s)
    return out


def wait_prompt(port, seat, kind, other_than=None, seconds=30):
    """The seat's state once its prompt is of `kind` (and not the prompt `other_than`)."""
    deadline = time.time() + seconds
    state = {}
    while time.time() < deadline:
        state = json.loads(request(port, "GET", "/api/state?seat=" + seat)[2])
        p = state.get("prompt")
        if p and p["kind"] == kind and p["id"] != other_than:
            return state
        time.sleep(0.1)
    return state


def consent(port, seat):
    """Consents for the seat: the first prompt of a game's person."""
    state = wait_prompt(port, seat, "consent")
    request(port, "POST", "/api/act?seat=" + seat, {"prompt": state["prompt"]["id"], "consent": True})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    args = ap.parse_args()
    navchat = os.path.join(args.bin, "clients/navchat")
    sim_bin = os.path.join(args.bin, "server/navchat-sim")
    checks = Checks()
    tmp = tempfile.mkdtemp(prefix="navchat_http_")
    servers = Servers(tmp)
    try:
        sample = os.path.join(tmp, "sample")
        subprocess.run([navchat, "sample", "--out", sample], check=True, capture_output=True)
        logs = os.path.join(tmp, "logs")
        servers.start(navchat, "up", "up", "--log-dir", logs)
        log = os.path.join(tmp, "web.jsonl")
        web, web_info = servers.start(navchat, "web", "human", "web", "--stack", logs, "--listen", "127.0.0.1:0",
                                      "--log", log, "--idle-seconds", "4")
        port = int(web_info["listening"].rsplit(":", 1)[1])
        host_token = urllib.parse.parse_qs(urllib.parse.urlparse(web_info["host"]).query)["host"][0]
        metrics_sim, metrics_info = servers.start(sim_bin, "metrics-sim", "--address", "127.0.0.1:0",
                                                  "--credential", "navigator:nav:metrics-test-token",
                                                  "--metrics-address", "127.0.0.1:0")
        mport = int(metrics_info["metrics"].rsplit(":", 1)[1].split("/")[0])

        # Bug 1: chunked bodies read whole before any check.
        before = rss_kib(web.pid)
        sent, answer = chunked_flood(port, "/api/act?seat=nope", 64 << 20)
        grew = rss_kib(web.pid) - before
        checks.check(answer.startswith("HTTP/1.1 413") and sent < (4 << 20) and grew < 8 * 1024,
                     "SecurityRegression.ChunkedBodyBoundedOnTheWebPage: 64 MiB chunked is refused with 413 after "
                     "%d KiB were taken; the server grew %d KiB (%s)" % (sent // 1024, grew, answer.split("\r\n")[0]))
        before = rss_kib(metrics_sim.pid)
        sent, answer = chunked_flood(mport, "/metrics", 20 << 20)
        grew = rss_kib(metrics_sim.pid) - before
        checks.check(answer.startswith("HTTP/1.1 413") and sent < (4 << 20) and grew < 8 * 1024,
                     "SecurityRegression.ChunkedBodyBoundedOnMetrics: 20 MiB chunked to /metrics is refused with 413 "
                     "after %d KiB; navchat-sim grew %d KiB" % (sent // 1024, grew))

        # Bug 2: slow bodies and long polls blocked the ports for everyone.
        held = slow_bodies(port, 50) + slow_bodies(mport, 50)
        t0 = time.monotonic()
        css = request(port, "GET", "/app.css", timeout=5)
        scrape = request(mport, "GET", "/metrics", timeout=5)
        took = time.monotonic() - t0
        checks.check(css[0] == 200 and scrape[0] == 200 and "navchat_rpcs_total" in scrape[2],
                     "SecurityRegression.SlowBodiesBlockNoOne: with 50 slow bodies on each port, GET /app.css (%d) and "
                     "a /metrics scrape (%d) answer (both in %.2f s)" % (css[0], scrape[0], took))
        for s in held:
            s.close()

        created = request(port, "POST", "/api/games?host=" + host_token,
                          {"episode": "0", "navigator": "person", "guide": "agent"})
        checks.check(created[0] == 200, "a host creates a person-navigator game (%d %s)" % (created[0], created[2][:100]))
        seat = json.loads(created[2])["links"]["navigator"].split("seat=")[1]
        consent(port, seat)
        state = wait_prompt(port, seat, "question")
        version = state["version"]
        polls, answered_at_once = [], []

        def poll():
            t = time.monotonic()
            status, _, _ = request(port, "GET", "/api/state?seat=%s&since=%d" % (seat, version), timeout=30)
            if status == 200 and time.monotonic() - t < 5:
                answered_at_once.append(1)
        for _ in range(60):
            th = threading.Thread(target=poll)
            th.start()
            polls.append(th)
        time.sleep(1)
        page = request(port, "GET", "/", timeout=5)
        games = request(port, "GET", "/api/games?host=" + host_token, timeout=5)
        checks.check(page[0] == 200 and games[0] == 200,
                     "SecurityRegression.LongPollsOfOneSeatBlockNoOne: with 60 long polls by one seat, / (%d) and "
                     "/api/games (%d) answer" % (page[0], games[0]))
        checks.check(len(answered_at_once) >= 56,
                     "polls beyond the seat's 4 are answered at once (%d of 60)" % len(answered_at_once))

        # The weaknesses: headers, Host, text cleaning, moves that wrapped; bug 5: typed JSON.
        page_status, page_headers, _ = request(port, "GET", "/")
        csp = page_headers.get("content-security-policy", "")
        checks.check(page_headers.get("x-frame-options") == "DENY" and "frame-ancestors 'none'" in csp and
                     page_headers.get("referrer-policy") == "no-referrer" and
                     page_headers.get("x-content-type-options") == "nosniff",
                     "SecurityRegression.FrameAndReferrerHeaders: %s" % page_headers)
        rebound = request(port, "GET", "/api/games?host=" + host_token, headers={"Host": "attacker.example:%d" % port})
        checks.check(rebound[0] == 421 and "attacker.example" in rebound[2] and host_token not in rebound[2],
                     "SecurityRegression.HostAllowList: a rebound name is refused (%d %s)" % (rebound[0], rebound[2]))
        # A second game (the first idles out): a question, three moves, then the person leaves.
        created = request(port, "POST", "/api/games?host=" + host_token,
                          {"episode": "0", "navigator": "person", "guide": "agent"})
        seat = json.loads(created[2])["links"]["navigator"].split("seat=")[1]
        consent(port, seat)
        state = wait_prompt(port, seat, "question")
        prompt = state["prompt"]["id"]
        question = request(port, "POST", "/api/act?seat=" + seat,
                           {"prompt": prompt, "text": "where \u202eis the plant\u200b?"})
        checks.check(question[0] == 200, "the question is taken (%d %s)" % (question[0], question[2]))
        state = wait_prompt(port, seat, "move")
        said = state["dialogue"][0]["text"] if state["dialogue"] else ""
        checks.check(said == "where is the plant?",
                     "SecurityRegression.BidiOverridesAreCleaned: the question reads %r" % said)
        prompt = state["prompt"]["id"]
        wrapped = request(port, "POST", "/api/act?seat=" + seat, {"prompt": prompt, "move": 4294967297})
        checks.check(wrapped[0] == 400 and "move:" in wrapped[2],
                     "SecurityRegression.MovesDoNotWrap: move 4294967297 is %d %s" % (wrapped[0], wrapped[2]))
        ask = request(port, "POST", "/api/act?seat=" + seat, {"prompt": prompt, "ask": "x"})
        stop = request(port, "POST", "/api/act?seat=" + seat, {"stop": 1, "prompt": prompt})
        nav5 = request(port, "POST", "/api/games?host=" + host_token, {"episode": "0", "navigator": 5})
        checks.check(ask[0] == 400 and "ask:" in ask[2] and stop[0] == 400 and "stop:" in stop[2] and nav5[0] == 400 and
                     "navigator:" in nav5[2] and
                     all("exception" not in (json.dumps(r[1]) + r[2]).lower() for r in (ask, stop, nav5)),
                     "SecurityRegression.WronglyTypedJsonIs400NamingTheField: %s / %s / %s" % (ask[2], stop[2], nav5[2]))

        # Bug 3: three moves, then the person leaves: the record holds them and replays to its score.
        for _ in range(3):
            r = request(port, "POST", "/api/act?seat=" + seat, {"prompt": state["prompt"]["id"], "move": 1})
            checks.check(r[0] == 200, "a move is taken (%d %s)" % (r[0], r[2]))
            state = wait_prompt(port, seat, "move", other_than=state["prompt"]["id"], seconds=10)
            if not state.get("prompt"):
                break
        deadline = time.time() + 30
        record = None
        while time.time() < deadline and record is None:
            if os.path.exists(log):
                for line in open(log):
                    rec = json.loads(line).get("record")  # consent and rating lines have none
                    if rec and rec.get("end_reason") == "abandoned" and rec.get("exchanges"):
                        record = rec
            time.sleep(0.5)
        actions = len(record.get("actions", [])) if record else -1
        points = len(record.get("trajectory", [])) if record else -1
        per_point = len(record.get("score", {}).get("gp_per_point", [])) if record else -1
        checks.check(record is not None and actions >= 3 and points == actions + 1 and per_point == points,
                     "SecurityRegression.AnAbandonedGamesRecordKeepsItsMoves: %d actions, %d trajectory points, %d "
                     "scored points" % (actions, points, per_point))
        if record is not None:
            exported = os.path.join(tmp, "abandoned.json")
            subprocess.run([navchat, "human", "export", "--log", log, "--end-reason", "abandoned", "--out", exported],
                           check=True, capture_output=True)
            game = max(json.load(open(exported)), key=lambda g: len(g["nav_steps"]))  # not the first game's
            json.dump([game], open(exported, "w"))
            results = os.path.join(tmp, "results.json")
            json.dump([{"inst_idx": game["idx"], "trajectory": [[v, 0, 0] for v in game["nav_steps"]]}], open(results, "w"))
            scored = subprocess.run([navchat, "score", "--data", sample, "--episodes", exported, "--results", results],
                                    capture_output=True, text=True)
            lines = [json.loads(l) for l in scored.stdout.splitlines() if l.startswith("{")]
            gp = record.get("score", {}).get("goal_progress", 0.0)
            checks.check(scored.returncode == 0 and lines and abs(lines[0]["goal_progress"] - gp) < 1e-6,
                         "its export replays to the score's GP (%s vs %.4f; rc %d) %s" %
                         (lines[0]["goal_progress"] if lines else None, gp, scored.returncode, scored.stderr[-300:]))
        for th in polls:
            th.join(timeout=30)
    finally:
        servers.stop()
    checks.finish()


if __name__ == "__main__":
    main()
