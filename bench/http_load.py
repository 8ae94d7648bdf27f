#!/usr/bin/env python3
"""The HTTP ports under hostile load (docs/security.md#http): `navchat human web` and a navchat-sim's
/metrics, each with HOSTILE connections held open against it — a third slow bodies (a byte a second),
a third long polls by one seat, a third chunked floods (each reconnecting 0.2 s after it is answered) — while a client
times GET / (and GET /metrics) one after another. Prints the latencies with no load and under load (the
same run, so the ratio means something on a shared machine) and what the hostile connections got.
Bounded: SECONDS of load (default 20), HOSTILE connections (default 200) per port.

  /usr/bin/python3 bench/http_load.py [--bin build] [--seconds 20] [--hostile 200]
"""
import argparse
import json
import multiprocessing
import os
import socket
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from navchat_py import Servers  # noqa: E402


def get_ms(port, path, timeout=10.0):
    t = time.monotonic()
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
            s.sendall(("GET %s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n\r\n" % (path, port)).encode())
            data = b""
            while True:
                got = s.recv(65536)
                if not got:
                    break
                data += got
        ok = data.startswith(b"HTTP/1.1 200")
    except OSError:
        ok = False
    return (time.monotonic() - t) * 1000, ok


def timed(port, path, n):
    ms, failed = [], 0
    for _ in range(n):
        m, ok = get_ms(port, path)
        ms.append(m)
        failed += 0 if ok else 1
        time.sleep(0.02)
    ms.sort()
    return {"p50": ms[len(ms) // 2], "p99": ms[min(len(ms) - 1, int(len(ms) * 0.99))], "max": ms[-1], "failed": failed}


class Hostile:
    """HOSTILE connections against one port until stopped; counts what they got."""

    def __init__(self, port, n, poll_path):
        self.port, self.stop, self.threads = port, threading.Event(), []
        self.got = {}
        self.lock = threading.Lock()
        kinds = ["slow", "poll", "flood"]
        for i in range(n):
            kind = kinds[i % 3] if poll_path else ["slow", "flood"][i % 2]
            th = threading.Thread(target=getattr(self, kind), args=(poll_path,) if kind == "poll" else (), daemon=True)
            th.start()
            self.threads.append(th)

    def count(self, what):
        with self.lock:
            self.got[what] = self.got.get(what, 0) + 1

    def answer(self, s):
        try:
            data = s.recv(64)
            return data.split(b"\r\n")[0].decode(errors="replace")[9:12] or "closed"
        except OSError:
            return "reset"

    def slow(self):
        while not self.stop.is_set():
            try:
                s = socket.create_connection(("127.0.0.1", self.port), timeout=30)
                s.sendall(("POST /api/act?seat=x HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Length: 1000\r\n\r\n" % self.port).encode())
                s.setblocking(False)
                answered = None
                while not self.stop.is_set() and answered is None:
                    try:
                        s.send(b"a")
                    except BlockingIOError:
                        pass
                    except OSError:
                        answered = "reset"
                        break
                    time.sleep(1)
                    try:
                        if s.recv(1, socket.MSG_PEEK):
                            s.setblocking(True)
                            answered = "slow " + self.answer(s)
                    except BlockingIOError:
                        pass
                    except OSError:
                        answered = "reset"
                s.close()
                if answered:
                    self.count(answered)
                self.stop.wait(0.2)
            except OSError:
                self.count("slow refused")
                time.sleep(0.2)

    def poll(self, path):
        while not self.stop.is_set():
            try:
                s = socket.create_connection(("127.0.0.1", self.port), timeout=30)
                s.sendall(("GET %s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n\r\n" % (path, self.port)).encode())
                self.count("poll " + self.answer(s))
                s.close()
                self.stop.wait(0.2)
            except OSError:
                self.count("poll refused")
                time.sleep(0.2)

    def flood(self):
        chunk = b"1000\r\n" + b"x" * 4096 + b"\r\n"
        while not self.stop.is_set():
            try:
                s = socket.create_connection(("127.0.0.1", self.port), timeout=30)
                s.sendall(("POST /api/act?seat=x HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nTransfer-Encoding: chunked\r\n\r\n" % self.port).encode())
                try:
                    for _ in range(4096):  # up to 16 MiB a connection
                        if self.stop.is_set():
                            break
                        s.sendall(chunk)
                except OSError:
                    pass
                self.count("flood " + self.answer(s))
                s.close()
                self.stop.wait(0.2)
            except OSError:
                self.count("flood refused")
                time.sleep(0.2)

    def end(self):
        self.stop.set()
        for th in self.threads:
            th.join(timeout=35)


def hostile_process(port, n, poll_path, seconds, out):
    """Runs Hostile for `seconds` in its own process (the timing client keeps its interpreter)."""
    h = Hostile(port, n, poll_path)
    time.sleep(seconds)
    h.end()
    out.put(h.got)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="build")
    ap.add_argument("--seconds", type=float, default=20)
    ap.add_argument("--hostile", type=int, default=200)
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="navchat_http_load_")
    servers = Servers(tmp)
    tokens = {"navigator": "bench-navigator-token", "guide": "bench-guide-token"}
    token_file = os.path.join(tmp, "tokens.json")
    json.dump(tokens, open(token_file, "w"))
    try:
        _, sim = servers.start(os.path.join(args.bin, "server/navchat-sim"), "sim", "--address", "127.0.0.1:0",
                               "--credential", "navigator:nav:" + tokens["navigator"],
                               "--credential", "guide+trusted:guide:" + tokens["guide"],
                               "--metrics-address", "127.0.0.1:0")
        mport = int(sim["metrics"].rsplit(":", 1)[1].split("/")[0])
        _, web = servers.start(os.path.join(args.bin, "clients/navchat"), "web", "human", "web", "--sim", sim["listening"],
                               "--token-file", token_file, "--listen", "127.0.0.1:0", "--idle-seconds", "600")
        port = int(web["listening"].rsplit(":", 1)[1])
        host = web["host"].split("host=")[1]
        created = socket.create_connection(("127.0.0.1", port))
        body = json.dumps({"episode": "0", "navigator": "person", "guide": "person"}).encode()
        created.sendall(("POST /api/games?host=%s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Length: %d\r\n\r\n" %
                         (host, port, len(body))).encode() + body)
        reply = b""
        while b"}}" not in reply:
            reply += created.recv(4096)
        seat = json.loads(reply.split(b"\r\n\r\n", 1)[1])["links"]["navigator"].split("seat=")[1]
        poll = "/api/state?seat=%s&since=999999" % seat  # never changes: each poll waits its 20 s

        n = 200
        quiet_page, quiet_metrics = timed(port, "/", n), timed(mport, "/metrics", n)
        queues = [multiprocessing.Queue(), multiprocessing.Queue()]
        procs = [multiprocessing.Process(target=hostile_process, args=(p, args.hostile, path, args.seconds + 3, q))
                 for p, path, q in ((port, poll, queues[0]), (mport, None, queues[1]))]
        for p in procs:
            p.start()
        time.sleep(2)
        end = time.monotonic() + args.seconds
        page, metrics = [], []
        while time.monotonic() < end:
            page.append(get_ms(port, "/"))
            metrics.append(get_ms(mport, "/metrics"))
            time.sleep(0.02)
        got = [q.get(timeout=60) for q in queues]
        for p in procs:
            p.join(timeout=60)

        def stats(xs):
            ms = sorted(m for m, _ in xs)
            return {"p50": ms[len(ms) // 2], "p99": ms[min(len(ms) - 1, int(len(ms) * 0.99))], "max": ms[-1],
                    "failed": sum(1 for _, ok in xs if not ok), "n": len(xs)}
        loaded_page, loaded_metrics = stats(page), stats(metrics)
        print("port      load                    n    p50 ms  p99 ms  max ms  failed")
        for name, quiet, loaded, h in (("web /", quiet_page, loaded_page, got[0]),
                                       ("/metrics", quiet_metrics, loaded_metrics, got[1])):
            print("%-9s none                  %4d  %6.1f  %6.1f  %6.1f  %d" % (name, n, quiet["p50"], quiet["p99"], quiet["max"], quiet["failed"]))
            print("%-9s %3d hostile            %4d  %6.1f  %6.1f  %6.1f  %d   (p99 x%.1f)" %
                  (name, args.hostile, loaded["n"], loaded["p50"], loaded["p99"], loaded["max"], loaded["failed"],
                   loaded["p99"] / max(quiet["p99"], 1e-3)))
            print("          hostile got: %s" % ", ".join("%s %d" % kv for kv in sorted(h.items())))
        ok = loaded_page["failed"] == 0 and loaded_metrics["failed"] == 0 and loaded_page["p99"] < 200
        print("http_load: %s (GET / p99 %.1f ms under %d hostile connections; the goal is < 200 ms)" %
              ("ok" if ok else "FAIL", loaded_page["p99"], args.hostile))
        return 0 if ok else 1
    finally:
        servers.stop()


if __name__ == "__main__":
    sys.exit(main())
