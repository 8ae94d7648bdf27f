"""navchat data fetch / verify against a loopback HTTP mirror laid out like raw.githubusercontent.com
(OWNER/REPO/COMMIT/PATH), built in a temporary folder from the real data (NAVCHAT_DATA_DIR): the fetched
root must equal the real data byte for byte; a corrupted upstream file is refused by its hash and named; an
interrupted download resumes with a Range request; a part file from an earlier run resumes, or restarts when
its bytes are wrong; a second run downloads nothing; --from imports with the same checks; verify finds a
changed file."""
import argparse
import filecmp
import hashlib
import http.server
import json
import os
import shutil
import ssl
import subprocess
import sys
import tempfile
import threading

FAILED = []

# niessner/Matterport tasks/benchmark/scenes_*.txt in upstream order (scan ids only): the mirror serves them
# as upstream has them; navchat derives matterport/splits.json from them.
SCENES = {
    "tasks/benchmark/scenes_train.txt": """17DRP5sb8fy 1LXtFkjw3qL 1pXnuDYAj8r 29hnd4uzFmX 5LpN3gDmAk7 5q7pvUzZiYa
        759xd9YjKW5 7y3sRwLe3Va 82sE5b5pLXE 8WUmhLawc2A aayBHfsNo7d ac26ZMwG7aT B6ByNegPMKs b8cTxDM8gDG cV4RVeZvu5T
        D7N2EKCX4Sj e9zR4mvMWw7 EDJbREhghzL GdvgFV5R1Z5 gTV8FGcVJC9 HxpKQynjfin i5noydFURQK JeFG25nYj2p JF19kD82Mey
        jh4fc5c5qoQ kEZ7cmS4wCh mJXqzFtmKg4 p5wJjkQkbXX Pm6F8kyY3z2 pRbA3pwrgk9 PuKPg4mmafe PX4nDJXEHrG qoiz87JEwZ2
        rPc6DW4iMge s8pcmisQ38h S9hNv5qa7GM sKLMLpTHeUy SN83YJsR3w2 sT4fr6TAbpF ULsKaCPVFJR uNb9QFRL6hY Uxmj2M2itWa
        V2XKFyX4ASd VFuaQ6m2Qom VVfe2KiqLaN Vvot9Ly1tCj vyrNrziPKCB VzqfbhrpDEA XcA2TqTSSAj 2n8kARJN3HM D7G3Y4RVNrH
        dhjEzFoUFzH E9uDoFAP3SH gZ6f7yhEvPG JmbYfDe2QKZ r1Q1Z4BcV1o r47D5H71a5s ur6pFq6Qu1A VLzqgDo317F YmJkqBEsHnH
        ZMojNkEp431""",
    "tasks/benchmark/scenes_val.txt": """2azQ1b91cZZ 8194nk5LbLH EU6Fwq7SyZv oLBMNvg9in8 QUCTc6BB5sX TbHJrupSAjP
        X7HyMhZNoso pLe4wQe7qrG x8F5xyUWy9e Z6MFQCViBuw zsNo4HB9uLZ""",
    "tasks/benchmark/scenes_test.txt": """2t7WUuJeko7 5ZKStnWn8Zo ARNzJeq3xxb fzynW3qQPVF jtcxE69GiFV pa4otMbVnkk
        q9vSo1VnCiC rqfALeAoiTq UwV83HsGsw3 wc2JMjhGNzB WYY7iVyf5p8 YFuZgdQ5vWj yqstnuAEVhm YVUC4YcDtcY gxdoqLR6rwA
        gYvKGZ5eRqb RPmz2sHmrrY Vt2qJdWjCF2""",
}


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        FAILED.append(what)


class Mirror(http.server.ThreadingHTTPServer):
    """Serves ROOT with Range support; paths in `cut` get their first response cut short (headers promise the
    whole file, half the body comes, then the connection closes). Every request is logged."""

    def __init__(self, root):
        self.root, self.cut, self.short, self.log, self.lock = root, set(), set(), [], threading.Lock()
        super().__init__(("127.0.0.1", 0), Handler)


class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):
        pass

    def do_GET(self):
        srv = self.server
        path = os.path.join(srv.root, self.path.lstrip("/"))
        rng = self.headers.get("Range")
        if not os.path.isfile(path):
            with srv.lock:
                srv.log.append((self.path, rng, 404))
            self.send_response(404)
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        data = open(path, "rb").read()
        start, status = 0, 200
        if rng and rng.startswith("bytes=") and rng.endswith("-"):
            start = int(rng[6:-1])
            if start >= len(data):
                with srv.lock:
                    srv.log.append((self.path, rng, 416))
                self.send_response(416)
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            status = 206
        body = data[start:]
        with srv.lock:
            cut, short = self.path in srv.cut, self.path in srv.short
            srv.cut.discard(self.path)
            srv.short.discard(self.path)
            srv.log.append((self.path, rng, status))
        if short:  # no Content-Length: the body ends where the connection does, half-way
            self.send_response(status)
            self.send_header("Connection", "close")
            self.end_headers()
            self.wfile.write(body[: len(body) // 2])
            self.close_connection = True
            return
        self.send_response(status)
        self.send_header("Content-Length", str(len(body)))
        if status == 206:
            self.send_header("Content-Range", "bytes %d-%d/%d" % (start, len(data) - 1, len(data)))
        self.end_headers()
        if cut:
            self.wfile.write(body[: len(body) // 2])
            self.wfile.flush()
            self.close_connection = True
            self.connection.shutdown(2)
            return
        self.wfile.write(body)


def run(nc, *args):
    p = subprocess.run([nc, *args], capture_output=True, text=True, timeout=600)
    lines = [json.loads(l) for l in p.stdout.splitlines() if l.startswith("{")]
    return p.returncode, lines, p.stderr


def same_tree(out, data, entries):
    """Every manifest file byte-identical, and nothing else left in OUT (no temp or part files)."""
    written = sorted(os.path.relpath(os.path.join(d, f), out) for d, _, fs in os.walk(out) for f in fs)
    want = sorted(e["path"] for e in entries)
    return written == want and all(filecmp.cmp(os.path.join(out, p), os.path.join(data, p), shallow=False)
                                   for p in want)


def https_checks(nc, tmp, root, data, cvdn):
    """The same mirror over HTTPS (a certificate for 127.0.0.1 made by openssl): fetched when navchat is given
    the certificate, refused naming the URL when it is not (the server's certificate is verified)."""
    cert, key = os.path.join(tmp, "cert.pem"), os.path.join(tmp, "key.pem")
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", key, "-out", cert],
                   check=True, capture_output=True)
    srv = Mirror(root)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.load_cert_chain(cert, key)
    srv.socket = ctx.wrap_socket(srv.socket, server_side=True)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    mirror = "https://127.0.0.1:%d" % srv.server_address[1]
    out = os.path.join(tmp, "out_https")
    rc, lines, err = run(nc, "data", "fetch", "--out", out, "--only", "cvdn", "--mirror", mirror, "--ca-cert", cert)
    check(rc == 0 and same_tree(out, data, cvdn), "fetch over HTTPS with the mirror's certificate " + err.strip()[-200:])
    out = os.path.join(tmp, "out_https2")
    rc, lines, err = run(nc, "data", "fetch", "--out", out, "--only", "cvdn", "--mirror", mirror,
                         "--ca-cert", "/etc/ssl/certs/ca-certificates.crt")
    check(rc == 1 and mirror in err and "SSL" in err and not any(fs for _, _, fs in os.walk(out)),
          "an HTTPS mirror whose certificate is not trusted is refused: " + err.strip().splitlines()[0][:200])
    srv.shutdown()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--navchat", required=True)
    ap.add_argument("--manifest", required=True)
    ap.add_argument("--data", required=True)
    a = ap.parse_args()
    nc, data = a.navchat, a.data
    if not os.path.isdir(os.path.join(data, "matterport/connectivity")):
        print(run(nc, "data", "verify", data)[2].strip())  # the one line: how to fetch the data
        return 77
    manifest = json.load(open(a.manifest))
    entries = manifest["files"]
    tmp = tempfile.mkdtemp(prefix="navchat_data_")
    root = os.path.join(tmp, "mirror")
    for e in entries:
        for s in e.get("sources", []):
            dst = os.path.join(root, s["repo"], s["commit"], s["upstream_path"])
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            open(dst, "w").write("".join(x + "\n" for x in SCENES[s["upstream_path"]].split()))
            got = hashlib.sha256(open(dst, "rb").read()).hexdigest()
            check(got == s["sha256"], "the mirror's %s has the manifest's upstream hash" % s["upstream_path"])
        if "repo" in e:
            dst = os.path.join(root, e["repo"], e["commit"], e["upstream_path"])
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            shutil.copyfile(os.path.join(data, e["path"]), dst)
    by_path = {e["path"]: e for e in entries}
    url = lambda p: "/%s/%s/%s" % (by_path[p]["repo"], by_path[p]["commit"], by_path[p]["upstream_path"])

    srv = Mirror(root)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    mirror = "http://127.0.0.1:%d" % srv.server_address[1]

    # The committed manifest's hashes are those of the real data, and the built-in one is the committed one.
    rc, lines, err = run(nc, "data", "verify", data)
    check(rc == 0 and lines[-1]["summary"]["verified"] == len(entries), "verify: the real data matches the manifest")
    rc, lines, err = run(nc, "data", "verify", data, "--manifest", a.manifest)
    check(rc == 0 and lines[-1]["summary"]["verified"] == len(entries), "verify --manifest: the same")

    # A corrupted upstream file: refused, named with its URL and both hashes, nothing written.
    bad = "cvdn/house_obj_regions.json"
    mirror_file = root + url(bad)
    original = open(mirror_file, "rb").read()
    open(mirror_file, "wb").write(original.replace(b'"bed"', b'"bad"', 1))
    got = hashlib.sha256(open(mirror_file, "rb").read()).hexdigest()
    out = os.path.join(tmp, "out")
    rc, lines, err = run(nc, "data", "fetch", "--out", out, "--only", "cvdn", "--mirror", mirror)
    check(rc == 1 and bad in err and mirror + url(bad) in err and by_path[bad]["sha256"] in err and got in err,
          "a corrupted file is refused, naming the file, its URL, the hash expected and got: " + err.strip()[:300])
    check(not os.path.exists(os.path.join(out, bad)) and not os.path.exists(os.path.join(out, bad + ".part")),
          "the corrupted file is not written, nor left as a part")
    check(os.path.isfile(os.path.join(out, "cvdn/house_target_tuple.json")), "the other cvdn files are fetched")
    open(mirror_file, "wb").write(original)

    # An interrupted download: the connection drops half-way; navchat resumes it with a Range request.
    big = "matterport/connectivity/B6ByNegPMKs_connectivity.json"
    srv.cut.add(url(big))
    srv.log.clear()
    rc, lines, err = run(nc, "data", "fetch", "--out", out, "--mirror", mirror)
    half = by_path[big]["size"] // 2
    reqs = [(r, s) for p, r, s in srv.log if p == url(big)]
    check(rc == 0 and lines[-1]["summary"]["failed"] == 0, "fetch from the mirror succeeds " + err.strip()[-300:])
    check(len(reqs) == 2 and reqs[0] == (None, 200) and reqs[1] == ("bytes=%d-" % half, 206),
          "the interrupted download resumed from byte %d: %s" % (half, reqs))
    check(lines[-1]["summary"].get("present") == 2, "the two cvdn files fetched before were kept, not downloaded")
    check(same_tree(out, data, entries), "the fetched root equals the real data byte for byte (%d files)" % len(entries))

    # A response that ends early without an error (no Content-Length): resumed as well.
    tuple_ = "cvdn/house_target_tuple.json"
    os.remove(os.path.join(out, tuple_))
    srv.short.add(url(tuple_))
    srv.log.clear()
    rc, lines, err = run(nc, "data", "fetch", "--out", out, "--only", "cvdn", "--mirror", mirror)
    half = by_path[tuple_]["size"] // 2
    check(rc == 0 and srv.log == [(url(tuple_), None, 200), (url(tuple_), "bytes=%d-" % half, 206)] and
          filecmp.cmp(os.path.join(out, tuple_), os.path.join(data, tuple_), shallow=False),
          "a response cut short without an error resumes: %s" % srv.log)

    # A second run downloads nothing; verify agrees.
    srv.log.clear()
    rc, lines, err = run(nc, "data", "fetch", "--out", out, "--mirror", mirror)
    check(rc == 0 and lines[-1]["summary"].get("present") == len(entries) and not srv.log,
          "a second fetch finds every file present and verified, and makes no request")
    rc, lines, err = run(nc, "data", "verify", out)
    check(rc == 0 and lines[-1]["summary"]["verified"] == len(entries), "verify: the fetched root")

    # A part file left by an earlier run resumes; one with wrong bytes is thrown away and fetched again.
    ndh = "ndh/val_seen.json"
    out2 = os.path.join(tmp, "out2")
    os.makedirs(os.path.join(out2, "ndh"))
    open(os.path.join(out2, ndh + ".part"), "wb").write(open(os.path.join(data, ndh), "rb").read()[:1000])
    srv.log.clear()
    rc, lines, err = run(nc, "data", "fetch", "--out", out2, "--only", "ndh", "--mirror", mirror)
    check(rc == 0 and srv.log == [(url(ndh), "bytes=1000-", 206)], "a part from an earlier run resumes: %s" % srv.log)
    check(filecmp.cmp(os.path.join(out2, ndh), os.path.join(data, ndh), shallow=False), "the resumed file is right")
    os.remove(os.path.join(out2, ndh))
    open(os.path.join(out2, ndh + ".part"), "wb").write(b"x" * 1000)
    srv.log.clear()
    rc, lines, err = run(nc, "data", "fetch", "--out", out2, "--only", "ndh", "--mirror", mirror)
    check(rc == 0 and [s for _, _, s in srv.log] == [206, 200], "a wrong part restarts from the beginning: %s" % srv.log)
    check(filecmp.cmp(os.path.join(out2, ndh), os.path.join(data, ndh), shallow=False), "the restarted file is right")

    # A file missing upstream: named with its URL and the HTTP status.
    gone = "matterport/connectivity/zsNo4HB9uLZ_connectivity.json"
    os.rename(root + url(gone), root + url(gone) + ".away")
    out3 = os.path.join(tmp, "out3")
    rc, lines, err = run(nc, "data", "fetch", "--out", out3, "--only", "graphs", "--mirror", mirror)
    check(rc == 1 and gone in err and "HTTP 404" in err and mirror + url(gone) in err,
          "a file missing upstream is named with its URL: " + err.strip()[:200])
    check(os.path.isfile(os.path.join(out3, "matterport/splits.json")), "the rest of its group is fetched")
    check(not os.path.exists(os.path.join(out3, gone)) and not os.path.exists(os.path.join(out3, gone + ".part")),
          "nothing is left of the missing file")
    os.rename(root + url(gone) + ".away", root + url(gone))

    # --from: a local copy, the same checks.
    out4 = os.path.join(tmp, "out4")
    rc, lines, err = run(nc, "data", "fetch", "--out", out4, "--from", data)
    check(rc == 0 and lines[-1]["summary"].get("imported") == len(entries) and same_tree(out4, data, entries),
          "--from imports the real data byte for byte " + err.strip()[-200:])
    copy = os.path.join(tmp, "copy")
    shutil.copytree(os.path.join(data, "ndh"), os.path.join(copy, "ndh"))
    with open(os.path.join(copy, ndh), "r+b") as f:
        f.seek(500)
        f.write(b"#")
    out5 = os.path.join(tmp, "out5")
    rc, lines, err = run(nc, "data", "fetch", "--out", out5, "--from", copy, "--only", "ndh")
    check(rc == 1 and ndh in err and by_path[ndh]["sha256"] in err and not os.path.exists(os.path.join(out5, ndh)),
          "--from refuses a changed file, naming it: " + err.strip()[:200])

    # verify: a changed file and a missing one, each named; a folder with no data gets the one-line hint.
    with open(os.path.join(out4, ndh), "r+b") as f:
        f.seek(500)
        f.write(b"#")
    os.remove(os.path.join(out4, gone))
    rc, lines, err = run(nc, "data", "verify", out4)
    s = lines[-1]["summary"]
    check(rc == 1 and s["mismatched"] == 1 and s["missing"] == 1 and ndh in err and gone in err,
          "verify names a changed and a missing file")
    rc, lines, err = run(nc, "data", "verify", os.path.join(tmp, "nothing"))
    check(rc == 1 and err.count("\n") == 1 and "navchat data fetch --out DIR" in err and "NAVCHAT_DATA_DIR=DIR" in err,
          "verify on no data: one line saying how to fetch it: " + err.strip())
    os.makedirs(os.path.join(tmp, "empty"))
    rc, lines, err = run(nc, "data", "verify", os.path.join(tmp, "empty"))
    check(rc == 1 and err.count("\n") == 1 and "navchat data fetch --out DIR" in err
          and lines[-1]["summary"]["missing"] == len(entries), "verify on an empty folder: the same one line")
    rc, _, err = run(nc, "data", "fetch", "--out", out5, "--only", "maps")
    check(rc == 1 and "unknown group 'maps'" in err, "--only names an unknown group")

    https_checks(nc, tmp, root, data, [e for e in entries if e["group"] == "cvdn"])

    srv.shutdown()
    shutil.rmtree(tmp)
    print("%d failed" % len(FAILED))
    return 1 if FAILED else 0


if __name__ == "__main__":
    sys.exit(main())
