"""All four processes over mutual TLS, with a CA and certificates made here by openssl: navchat-sim,
navchat-navigator, navchat-guide and navchat-coordinator each serve TLS and require a client
certificate; the agents and the coordinator present theirs upstream; `navchat eval` plays games through
the coordinator with its own. A client with no certificate, with one from another CA, or in plaintext is
refused by every server. Each server's /metrics passes `promtool check metrics` and counts the calls
made; the plaintext health port reports SERVING, then NOT_SERVING while a SIGTERMed server drains.

usage: /usr/bin/python3 mtls_test.py --bin BUILD --proto-dir proto
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.dirname(__file__))
import navchat_py  # noqa: E402

args, pb, rpc, apb, arpc = navchat_py.stack_setup()
import grpc  # noqa: E402

B = args.bin
NAVCHAT = os.path.join(B, "clients/navchat")
T = {"nav": "nav-" + "n" * 20, "guide": "guide-" + "g" * 20, "eval": "eval-" + "e" * 20, "oracle": "orc-" + "o" * 20}
tmp = tempfile.mkdtemp(prefix="navchat_mtls_")
checks = navchat_py.Checks()
running = navchat_py.Servers(tmp)
for tool in ("openssl", "promtool"):
    if shutil.which(tool) is None:
        print("FAIL %s is not installed (deploy/install-deps.sh installs it)" % tool)
        sys.exit(1)


def openssl(*a):
    subprocess.run(["openssl", *a], check=True, capture_output=True, cwd=tmp)


def make_ca(name):
    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", name + ".key", "-out", name + ".pem",
            "-days", "2", "-subj", "/CN=" + name)


def make_cert(name, ca, extensions):
    """A key and a certificate `ca` signed, with the given X.509v3 extensions."""
    openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", name + ".key", "-out", name + ".csr", "-subj", "/CN=" + name)
    with open(os.path.join(tmp, name + ".ext"), "w") as f:
        f.write(extensions + "\n")
    openssl("x509", "-req", "-in", name + ".csr", "-CA", ca + ".pem", "-CAkey", ca + ".key", "-CAcreateserial",
            "-out", name + ".pem", "-days", "2", "-extfile", name + ".ext")


def p(name):
    return os.path.join(tmp, name)


def serve(binary, *a):
    return running.start(binary, os.path.basename(binary), "--address", "127.0.0.1:0", "--shutdown-grace-seconds", "1",
                         "--metrics-address", "127.0.0.1:0", "--health-address", "127.0.0.1:0", *a)


def health(address):
    """grpc.health.v1.Health/Check over plaintext: 'SERVING', 'NOT_SERVING' or the error code."""
    channel = grpc.insecure_channel(address)
    check = channel.unary_unary("/grpc.health.v1.Health/Check", request_serializer=lambda x: x,
                                response_deserializer=lambda x: x)
    try:
        reply = check(b"", timeout=5)
        return {b"\x08\x01": "SERVING", b"\x08\x02": "NOT_SERVING"}.get(reply, repr(reply))
    except grpc.RpcError as e:
        return e.code().name
    finally:
        channel.close()


try:
    make_ca("ca")
    make_ca("other-ca")
    make_cert("server", "ca", "subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth")
    make_cert("client", "ca", "extendedKeyUsage=clientAuth")
    make_cert("stranger", "other-ca", "extendedKeyUsage=clientAuth")
    serve_tls = ["--tls-cert", p("server.pem"), "--tls-key", p("server.key"), "--tls-client-ca", p("ca.pem")]
    creds = navchat_py.write_credentials(p("creds.json"), T)

    sim, sim_info = serve(os.path.join(B, "server/navchat-sim"), "--credentials", creds, *serve_tls)
    sim_client = ["--sim", sim_info["listening"], "--sim-tls-ca", p("ca.pem"), "--sim-tls-client-cert",
                  p("client.pem"), "--sim-tls-client-key", p("client.key"), "--credentials", creds]
    nav, nav_info = serve(os.path.join(B, "agents/navchat-navigator"), "--policy", "teacher", "--oracle-token",
                          T["oracle"], *sim_client, *serve_tls)
    guide, guide_info = serve(os.path.join(B, "agents/navchat-guide"), "--policy", "scripted", "--token", T["guide"],
                              *sim_client, *serve_tls)
    coord, coord_info = serve(os.path.join(B, "server/navchat-coordinator"), "--sim", sim_info["listening"],
                              "--navigator", nav_info["listening"], "--guide", guide_info["listening"],
                              "--navigator-token", T["nav"], "--tls-ca", p("ca.pem"), "--tls-client-cert",
                              p("client.pem"), "--tls-client-key", p("client.key"), "--credentials", creds, *serve_tls)
    servers = {"navchat-sim": sim_info, "navchat-navigator": nav_info, "navchat-guide": guide_info,
               "navchat-coordinator": coord_info}

    # Games over mutual TLS on every hop.
    out = p("eval")
    r = subprocess.run([NAVCHAT, "eval", "--coordinator", coord_info["listening"], "--token", T["eval"], "--split",
                        "sample", "--history", "all", "--out", out, "--quiet", "--tls-ca", p("ca.pem"),
                        "--tls-client-cert", p("client.pem"), "--tls-client-key", p("client.key")],
                       capture_output=True, text=True, timeout=180)
    if r.returncode != 0:
        print(r.stdout, r.stderr)
    summary = json.load(open(os.path.join(out, "summary.json"))) if r.returncode == 0 else {"conditions": [{}]}
    c = summary["conditions"][0]
    checks.check(r.returncode == 0 and c.get("games", 0) >= 2 and c.get("failed") == 0 and c.get("scored") == c.get("games"),
                 "navchat eval plays and scores %s games through four processes over mutual TLS" % c.get("games"))

    # Every server refuses a client without a certificate, with another CA's, and in plaintext.
    with open(p("ca.pem"), "rb") as f:
        ca = f.read()
    with open(p("stranger.pem"), "rb") as f, open(p("stranger.key"), "rb") as k:
        stranger = (k.read(), f.read())
    md = [("authorization", "Bearer " + T["eval"])]
    for name, info in servers.items():
        refused = []
        for what, creds_ in (("no certificate", grpc.ssl_channel_credentials(root_certificates=ca)),
                             ("another CA's certificate",
                              grpc.ssl_channel_credentials(root_certificates=ca, private_key=stranger[0],
                                                           certificate_chain=stranger[1])),
                             ("plaintext", None)):
            channel = (grpc.secure_channel(info["listening"], creds_) if creds_ else
                       grpc.insecure_channel(info["listening"]))
            call = channel.unary_unary("/grpc.health.v1.Health/Check", request_serializer=lambda x: x,
                                       response_deserializer=lambda x: x)
            try:
                call(b"", timeout=5, metadata=md)
            except grpc.RpcError as e:
                if e.code() == grpc.StatusCode.UNAVAILABLE:
                    refused.append(what)
            channel.close()
        checks.check(len(refused) == 3, "%s refuses a client with %s" % (name, ", ".join(refused) or "nothing refused"))

    # The human play page over HTTPS with client certificates; it reaches the simulator over mutual TLS.
    tokens = p("tokens.json")
    with open(tokens, "w") as f:
        json.dump({"navigator": T["nav"], "guide": T["guide"], "evaluator": T["eval"]}, f)
    web = subprocess.Popen([NAVCHAT, "human", "web", "--sim", sim_info["listening"], "--token-file", tokens,
                            "--listen", "127.0.0.1:0", "--tls-cert", p("server.pem"), "--tls-key", p("server.key"),
                            "--tls-client-ca", p("ca.pem"), "--tls-ca", p("ca.pem"), "--tls-client-cert",
                            p("client.pem"), "--tls-client-key", p("client.key")],
                           stdout=subprocess.PIPE, stderr=open(p("web.log"), "w"), text=True)
    running.procs.append(web)
    web_info = json.loads(web.stdout.readline() or "{}")
    host = web_info.get("host", "")

    def curl(*a):
        return subprocess.run(["curl", "-s", "-o", "/dev/null", "-w", "%{http_code}", "--cacert", p("ca.pem"), *a],
                              capture_output=True, text=True, timeout=20).stdout

    def games(*a):
        return subprocess.run(["curl", "-s", "--cacert", p("ca.pem"), *a], capture_output=True, text=True,
                              timeout=20).stdout

    listing = games("--cert", p("client.pem"), "--key", p("client.key"),
                    host.replace("/?host=", "/api/episodes?host="))
    page = curl("--cert", p("client.pem"), "--key", p("client.key"), host)
    checks.check(host.startswith("https://") and page == "200" and '"scan"' in listing,
                 "the play page serves HTTPS to a browser with a client certificate (%s) and lists the simulator's "
                 "episodes over mutual TLS (%s)" % (page, listing[:80]))
    checks.check(curl(host) in ("000", "") and curl("--cert", p("stranger.pem"), "--key", p("stranger.key"), host) in ("000", ""),
                 "the play page refuses a browser without a certificate or with another CA's")

    # /metrics of all four: valid Prometheus text that counted this evaluation.
    def metrics(info):
        return urllib.request.urlopen(info["metrics"], timeout=10).read().decode()

    expected = {"navchat-sim": 'navchat_rpcs_total{method="Act",code="OK"}',
                "navchat-navigator": 'navchat_rpcs_total{method="Rollout",code="OK"}',
                "navchat-guide": 'navchat_rpcs_total{method="Answer",code="OK"}',
                "navchat-coordinator": 'navchat_rpcs_total{method="PlayGame",code="OK"}'}
    for name, info in servers.items():
        text = metrics(info)
        lint = subprocess.run(["promtool", "check", "metrics"], input=text, capture_output=True, text=True)
        checks.check(lint.returncode == 0, "%s /metrics passes promtool check metrics %s" % (name, lint.stdout + lint.stderr))
        counted = [line for line in text.splitlines() if line.startswith(expected[name] + " ")]
        checks.check(counted and float(counted[0].split()[-1]) > 0, "%s counts %s" % (name, counted[0] if counted else expected[name]))
        checks.check("navchat_rpc_latency_seconds_bucket" in text, "%s has latency histograms" % name)
    coord_text = metrics(coord_info)
    checks.check('navchat_games_total{end_reason="stopped"}' in coord_text and "navchat_branches_total" in coord_text,
                 "the coordinator counts games by end reason and branches")

    # Health on the plaintext port; SIGTERM drains (NOT_SERVING) before stopping.
    checks.check(all(health(i["health"]) == "SERVING" for i in servers.values()), "every health port reports SERVING")
    drained, drained_info = serve(os.path.join(B, "server/navchat-sim"), "--credentials", creds, "--drain-seconds", "2",
                                  *serve_tls)
    drained.send_signal(signal.SIGTERM)
    time.sleep(0.5)
    during = health(drained_info["health"])
    rc = drained.wait(timeout=15)
    checks.check(during == "NOT_SERVING" and rc == 0, "a SIGTERMed server reports NOT_SERVING while it drains, then "
                 "exits 0 (%s, rc %s)" % (during, rc))
finally:
    running.stop()
checks.finish()
