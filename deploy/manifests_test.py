#!/usr/bin/env python3
"""The deploy files render, and every command line in them is one the binaries take.

1. The tools: `promtool check config deploy/prometheus.yml`; `deploy/k8s/make-secrets.sh` into a temporary
   folder (a CA, certificates, token key, credentials and an overlay of deploy/k8s); `kubectl kustomize` of
   deploy/k8s, of every kustomization under it (the Jobs) and of that overlay; `docker-compose config` of
   deploy/compose.yaml with NAVCHAT_SECRETS set to the folder (and refused without it). A missing tool
   fails the test: deploy/install-deps.sh installs them all.
2. Every container of the rendered Kubernetes objects and of the compose services: its command (command +
   args) with $(VAR) expanded from the container's env as the kubelet does (an Indexed Job once per index,
   its completion index from the downward API), ${VAR} as compose does, run from the build tree with
   NAVCHAT_CHECK_FLAGS=1 (the binaries parse their flags, print {"flags": "ok"} and exit).
3. The wiring the binaries cannot check alone: each dns:/// target names a Service (or compose name or
   alias) whose pods listen on that port, and whose certificate (make-secrets.sh's) names that host; a
   TLS server's clients give a CA and, where it asks for one, a client certificate; each file a flag names
   is mounted (a Secret's key, a volume, the image's world); servers have Kubernetes' gRPC probes on their
   --health-address port; --shard I/N of an Indexed Job has N = completions and the merge reads exactly
   the shards' --out folders; the RMM Job's WORLD_SIZE is its completions and MASTER_ADDR a Service that
   selects rank 0 alone; Prometheus scrapes every compose server's --metrics-address; the Dockerfile
   copies every binary the manifests run; the base's Secrets are placeholders, the overlay's are not.
4. Least privilege: everything a container is given (every key of each Secret mounted, each compose
   secret, its env and command line) holds no secret it does not need, and the ones it needs. Secrets:
   make-secrets.sh's five tokens, the token key, the game-token key and the private keys. Needs:
   navchat-sim the token key, the game-token key and sim.key (its credentials file holds token hashes
   only); a navigator its key and, with --policy=teacher, the oracle token; the guide its key and token;
   the coordinator its key, the navigator token and the game-token key;
   `navchat eval` eval.key and the evaluator token; the merge and training nothing. The hashed files load
   (navchat-sim, navchat-coordinator serve on them), and an older folder with tokens in clear is refused.

usage: /usr/bin/python3 manifests_test.py --build BUILD_DIR --repo REPO_DIR
"""
import argparse
import base64
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field

import yaml

# Where each binary the manifests run lies in the build tree.
BINARIES = {
    "navchat-sim": "server/navchat-sim",
    "navchat-coordinator": "server/navchat-coordinator",
    "navchat-navigator": "agents/navchat-navigator",
    "navchat-guide": "agents/navchat-guide",
    "navchat-train": "agents/navchat-train",
    "navchat": "clients/navchat",
}
SERVERS = {"navchat-sim", "navchat-navigator", "navchat-guide", "navchat-coordinator"}
# Containers of other images: their command lines are not ours to check.
FOREIGN_IMAGES = ("prom/prometheus",)
# A client's upstream flags: target flag -> (its CA flag, its client-certificate flag).
_AGENT_TLS = {"--sim": ("--sim-tls-ca", "--sim-tls-client-cert")}
_TLS = ("--tls-ca", "--tls-client-cert")
CLIENT_TLS = {
    "navchat-navigator": _AGENT_TLS,
    "navchat-guide": _AGENT_TLS,
    "navchat-coordinator": {"--sim": _TLS, "--navigator": _TLS, "--guide": _TLS},
    "navchat": {"--coordinator": _TLS, "--sim": _TLS, "--navigator": _TLS, "--guide": _TLS},
}
WORKLOADS = {"Deployment", "StatefulSet", "DaemonSet", "ReplicaSet", "Job", "CronJob", "Pod"}
INDEX_ANNOTATION = "batch.kubernetes.io/job-completion-index"
IMAGE_PATHS = ("/opt/navchat/world",)  # what the Dockerfile puts in the image besides the binaries


@dataclass
class Mount:
    kind: str                 # secret | volume | file (a compose secret)
    keys: set = None          # a Kubernetes Secret's keys
    secret: str = ""          # its name
    sources: tuple = ()       # the Secrets whose keys it shows (one; several for a projected volume)


@dataclass
class Container:
    where: str                # manifest file and object, for messages
    name: str
    argv: list
    env: dict
    mounts: dict              # mount path -> Mount
    labels: dict = field(default_factory=dict)
    namespace: str = ""
    probes: dict = field(default_factory=dict)
    index: int = None         # an Indexed Job's completion index
    image: str = ""
    names: set = field(default_factory=set)         # compose: the service's name and aliases
    secret_files: dict = field(default_factory=dict)  # compose: secret name -> file
    secret_env: list = field(default_factory=list)    # Kubernetes: (Secret, key or None for all) its env reads

    @property
    def program(self):
        return os.path.basename(self.argv[0]) if self.argv else ""

    def flags(self):
        """--name=value tokens (and bare --name) -> list of values; positional arguments under ''."""
        out = {}
        for a in self.argv[1:]:
            if a.startswith("--"):
                k, _, v = a.partition("=")
                out.setdefault(k, []).append(v)
            elif not a.startswith("-"):
                out.setdefault("", []).append(a)
        return out

    def flag(self, name):
        v = self.flags().get(name)
        return v[-1] if v else None


class Checks:
    def __init__(self):
        self.failures = []

    def fail(self, where, message):
        self.failures.append(f"{where}: {message}")
        print(f"FAIL {where}: {message}", flush=True)

    def check(self, ok, where, message):
        if not ok:
            self.fail(where, message)
        return ok


def run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, **kw)


def need_tools(checks):
    missing = [t for t in ("kubectl", "docker-compose", "promtool", "openssl") if shutil.which(t) is None]
    for t in missing:
        checks.fail(t, "not installed (deploy/install-deps.sh installs it)")
    return not missing


def expand_k8s(s, env):
    """The kubelet's $(VAR) expansion: $$ is a literal $, an undeclared $(VAR) stays as written."""
    return re.sub(r"\$\$|\$\(([A-Za-z_][A-Za-z0-9_]*)\)",
                  lambda m: "$" if m.group(0) == "$$" else env.get(m.group(1), m.group(0)), s)


def port_of(address):
    return address.rsplit(":", 1)[-1] if address and ":" in address else None


# ---- Kubernetes ---------------------------------------------------------------------------------------

def kustomize(path, checks):
    r = run(["kubectl", "kustomize", path])
    if not checks.check(r.returncode == 0, path, f"kubectl kustomize failed: {r.stderr.strip()}"):
        return []
    try:
        return [d for d in yaml.safe_load_all(r.stdout) if d]
    except yaml.YAMLError as e:
        checks.fail(path, f"kubectl kustomize printed no YAML: {e}")
        return []


def origins(kustomization_dir, repo):
    """(kind, name) -> the manifest file (relative to the repository) that defines it."""
    with open(os.path.join(kustomization_dir, "kustomization.yaml")) as f:
        k = yaml.safe_load(f) or {}
    out = {}
    for r in k.get("resources", []):
        path = os.path.join(kustomization_dir, r)
        if os.path.isfile(path):
            with open(path) as f:
                for d in yaml.safe_load_all(f):
                    if d:
                        out[(d.get("kind"), d.get("metadata", {}).get("name"))] = os.path.relpath(path, repo)
    return out


def dns_target(checks, c, flag, prefix=""):
    """c's `flag` as (host, port) when it is dns:///HOST:PORT; (None, None) when unset, or (after a failed
    check) when it is something else."""
    target = c.flag(flag)
    if not target:
        return None, None
    m = re.fullmatch(r"dns:///([^:/]+):(\d+)", target)
    if not checks.check(m, c.where, f"{prefix}{flag}={target}: expected dns:///NAME:PORT"):
        return None, None
    return m.groups()


def pod_template(obj):
    spec = obj.get("spec", {})
    if obj["kind"] == "Pod":
        return obj.get("metadata", {}), spec
    if obj["kind"] == "CronJob":
        spec = spec.get("jobTemplate", {}).get("spec", {})
    t = spec.get("template", {})
    return t.get("metadata", {}), t.get("spec", {})


def k8s_containers(source, docs, secrets, files):
    out = []
    for obj in docs:
        if obj.get("kind") not in WORKLOADS:
            continue
        meta, pod = pod_template(obj)
        name = obj["metadata"]["name"]
        source = files.get((obj["kind"], name), source)
        indexed = obj["kind"] == "Job" and obj["spec"].get("completionMode") == "Indexed"
        indices = range(int(obj["spec"].get("completions", 1))) if indexed else [None]
        volumes = {v["name"]: v for v in pod.get("volumes", [])}
        for c in pod.get("initContainers", []) + pod.get("containers", []):
            mounts = {}
            for m in c.get("volumeMounts", []):
                v = volumes.get(m["name"], {})
                if "secret" in v:
                    sname = v["secret"]["secretName"]
                    mounts[m["mountPath"].rstrip("/")] = Mount("secret", secrets.get(sname, set()), sname, (sname,))
                elif "projected" in v:
                    keys, names = set(), []
                    for src in v["projected"].get("sources", []):
                        if "secret" in src:
                            names.append(src["secret"].get("name"))
                            keys |= secrets.get(names[-1], set())
                    mounts[m["mountPath"].rstrip("/")] = Mount("secret", keys, sources=tuple(names))
                else:
                    mounts[m["mountPath"].rstrip("/")] = Mount("volume")
            secret_env = [(e["valueFrom"]["secretKeyRef"]["name"], e["valueFrom"]["secretKeyRef"]["key"])
                          for e in c.get("env", []) if "secretKeyRef" in e.get("valueFrom", {})]
            secret_env += [(e["secretRef"]["name"], None) for e in c.get("envFrom", []) if "secretRef" in e]
            for index in indices:
                env = {}
                for e in c.get("env", []):
                    if "value" in e:
                        env[e["name"]] = expand_k8s(str(e["value"]), env)
                    elif e.get("valueFrom", {}).get("fieldRef", {}).get("fieldPath", "").endswith(f"['{INDEX_ANNOTATION}']"):
                        env[e["name"]] = str(index) if index is not None else "0"
                    else:
                        env[e["name"]] = "test-value"
                argv = [expand_k8s(str(a), env) for a in c.get("command", []) + c.get("args", [])]
                labels = dict(meta.get("labels", {}))
                if obj["kind"] == "Job":  # what the Job controller adds to its pods
                    labels.update({"job-name": name, "batch.kubernetes.io/job-name": name})
                    if index is not None:
                        labels[INDEX_ANNOTATION] = str(index)
                where = f"{source}: {obj['kind']}/{name}" + (f" (index {index})" if index is not None else "")
                probes = {p: c[p] for p in ("startupProbe", "readinessProbe", "livenessProbe") if p in c}
                out.append(Container(where, c["name"], argv, env, mounts, labels,
                                     obj["metadata"].get("namespace", ""), probes, index, c.get("image", ""),
                                     secret_env=secret_env))
    return out


def secret_keys(docs):
    keys, data = {}, {}
    for d in docs:
        if d.get("kind") == "Secret":
            values = {k: base64.b64decode(v).decode(errors="replace") for k, v in d.get("data", {}).items()}
            values.update(d.get("stringData", {}))
            keys[d["metadata"]["name"]] = set(values)
            data[d["metadata"]["name"]] = values
    return keys, data


def check_k8s_wiring(checks, containers, docs, secret_data):
    services = {d["metadata"]["name"]: d for d in docs if d.get("kind") == "Service"}

    def backends(svc):
        sel = svc["spec"].get("selector", {})
        return [c for c in containers if sel and all(c.labels.get(k) == v for k, v in sel.items())]

    def cert_of(server):  # the PEM of its --tls-cert, from the Secret mounted there
        path = server.flag("--tls-cert")
        m = server.mounts.get(os.path.dirname(path))
        return secret_data.get(m.secret, {}).get(os.path.basename(path)) if m and m.kind == "secret" else None

    for c in containers:
        if c.program in SERVERS:
            health = port_of(c.flag("--health-address"))
            if checks.check(health, c.where, f"container {c.name}: a server without --health-address"):
                for p in ("readinessProbe", "livenessProbe"):
                    port = c.probes.get(p, {}).get("grpc", {}).get("port")
                    checks.check(str(port) == health, c.where,
                                 f"container {c.name}: {p} must be a gRPC probe on the health port {health} (is {c.probes.get(p)})")
        for flag, (ca_flag, cert_flag) in CLIENT_TLS.get(c.program, {}).items():
            host, port = dns_target(checks, c, flag, f"container {c.name}: ")
            if host is None:
                continue
            target = c.flag(flag)
            svc = services.get(host.split(".")[0])
            if not checks.check(svc, c.where, f"container {c.name}: {flag}={target}: no Service {host}"):
                continue
            checks.check(any(str(p["port"]) == port for p in svc["spec"].get("ports", [])), c.where,
                         f"container {c.name}: {flag}={target}: Service {host} has no port {port}")
            pods = [b for b in backends(svc) if b.program in SERVERS]
            if not checks.check(pods, c.where, f"container {c.name}: {flag}={target}: Service {host} selects no server"):
                continue
            for b in pods:
                checks.check(port_of(b.flag("--address")) == port, c.where,
                             f"container {c.name}: {flag}={target}: {b.where} listens on {b.flag('--address')}")
                if b.flag("--tls-cert"):
                    checks.check(c.flag(ca_flag), c.where, f"container {c.name}: {b.where} serves TLS: give {ca_flag}")
                    pem = cert_of(b)
                    if checks.check(pem, b.where, f"container {b.name}: no Secret holds --tls-cert={b.flag('--tls-cert')}"):
                        names = san_names(pem)
                        checks.check(host in names, c.where,
                                     f"container {c.name}: {flag}={target}: {b.where}'s certificate names {sorted(names)}, not {host}")
                if b.flag("--tls-client-ca"):
                    checks.check(c.flag(cert_flag), c.where, f"container {c.name}: {b.where} asks for client certificates: give {cert_flag}")
        # The RMM rendezvous: MASTER_ADDR a Service selecting the rank-0 pod alone.
        if c.program == "navchat-train" and c.flag("--world-size") not in (None, "1"):
            host = c.flag("--master-addr") or c.env.get("MASTER_ADDR")
            svc = services.get(host or "")
            if checks.check(svc, c.where, f"container {c.name}: the master address {host} is no Service"):
                checks.check(svc["spec"].get("clusterIP") == "None", c.where, f"Service {host}: must be headless")
                ranks = [b.index for b in backends(svc)]
                checks.check(ranks == [0], c.where, f"Service {host} selects the ranks {ranks}, not rank 0 alone")


def check_jobs(checks, docs, containers):
    for obj in docs:
        if obj.get("kind") != "Job" or obj["spec"].get("completionMode") != "Indexed":
            continue
        n = str(obj["spec"].get("completions"))
        where = f"Job/{obj['metadata']['name']}"
        checks.check(str(obj["spec"].get("parallelism", n)) == n, where, f"parallelism differs from completions {n}")
        for c in containers:
            if not c.where.endswith(f": {where} (index {c.index})"):
                continue
            shard = c.flag("--shard")
            if shard is not None:
                checks.check(shard == f"{c.index}/{n}", c.where, f"--shard={shard}: expected {c.index}/{n} (completions {n})")
            if c.program == "navchat-train":
                ws = c.flag("--world-size") or c.env.get("WORLD_SIZE")
                rank = c.flag("--rank") or c.env.get("RANK")
                checks.check(ws == n and rank == str(c.index), c.where, f"rank {rank} of {ws}: expected {c.index} of {n}")


def check_merge(checks, label, shards, merges):
    """Every merge reads exactly the shards' --out folders, and the shards cover 0..N-1 once."""
    if not shards and not merges:
        return
    outs = sorted(s.flag("--out") for s in shards)
    got = sorted(s.flag("--shard") for s in shards)
    n = {s.partition("/")[2] for s in got}
    whole = len(n) == 1 and n != {""} and got == sorted(f"{i}/{min(n)}" for i in range(int(min(n))))
    checks.check(whole, label, f"the shards {got} are not 0..N-1 of one N")
    for m in merges:
        checks.check(sorted(m.flags().get("", [])[2:]) == outs, m.where,
                     f"container {m.name}: merges {m.flags().get('', [])[2:]}, the shards write {outs}")


def check_paths(checks, c, image_paths):
    """Each absolute path a flag names is mounted: a Secret's key, in a volume, or in the image."""
    for a in c.argv[1:]:
        v = a.partition("=")[2] if a.startswith("--") else a
        if not v.startswith("/"):
            continue
        if any(v == p or v.startswith(p + "/") for p in image_paths):
            continue
        mount = max((m for m in c.mounts if v == m or v.startswith(m + "/")), key=len, default=None)
        if not checks.check(mount, c.where, f"container {c.name}: {a}: nothing is mounted there"):
            continue
        m = c.mounts[mount]
        if m.kind == "secret" and v != mount:
            checks.check(v[len(mount) + 1:] in m.keys, c.where,
                         f"container {c.name}: {a}: the Secret mounted at {mount} has no key {v[len(mount) + 1:]} ({sorted(m.keys)})")


# ---- compose ------------------------------------------------------------------------------------------

def compose_containers(source, config):
    out = []
    for name, s in config.get("services", {}).items():
        cmd = s.get("command", [])
        argv = shlex.split(cmd) if isinstance(cmd, str) else [str(a) for a in cmd]
        argv = [a.replace("$$", "$") for a in argv]
        env = s.get("environment", {}) or {}
        if isinstance(env, list):
            env = dict(e.partition("=")[::2] for e in env)
        mounts = {}
        for sec in s.get("secrets", []):
            sname = sec if isinstance(sec, str) else sec["source"]
            target = sname if isinstance(sec, str) else sec.get("target", sname)
            mounts[target if target.startswith("/") else f"/run/secrets/{target}"] = Mount("file")
        for v in s.get("volumes", []):
            target = v["target"] if isinstance(v, dict) else v.split(":")[1]
            mounts[target.rstrip("/")] = Mount("volume")
        aliases = set()
        for net in (s.get("networks") or {}).values():
            aliases |= set((net or {}).get("aliases", []))
        files = {}
        for sec in s.get("secrets", []):
            sname = sec if isinstance(sec, str) else sec["source"]
            files[sname] = config["secrets"][sname]["file"]
        out.append(Container(f"{source}: service {name}", name, argv, {k: str(v) for k, v in env.items()}, mounts,
                             image=s.get("image", ""), names={name} | aliases, secret_files=files))
    return out


def check_compose(checks, containers, prometheus):
    for c in containers:
        for a in c.argv[1:]:
            v = a.partition("=")[2] if a.startswith("--") else a
            if v.startswith("/run/secrets/"):
                checks.check(v in c.mounts, c.where, f"{a}: the service has no such secret")
            elif v.startswith("/") and not v.startswith(IMAGE_PATHS):
                checks.check(any(v.startswith(m + "/") or v == m for m in c.mounts), c.where, f"{a}: nothing is mounted there")
        for flag, (ca_flag, cert_flag) in CLIENT_TLS.get(c.program, {}).items():
            host, port = dns_target(checks, c, flag)
            if host is None:
                continue
            target = c.flag(flag)
            pods = [b for b in containers if host in b.names and b.program in SERVERS]
            if not checks.check(pods, c.where, f"{flag}={target}: no server is named or aliased {host}"):
                continue
            for b in pods:
                checks.check(port_of(b.flag("--address")) == port, c.where, f"{flag}={target}: {b.where} listens on {b.flag('--address')}")
                if b.flag("--tls-cert"):
                    checks.check(c.flag(ca_flag), c.where, f"{b.where} serves TLS: give {ca_flag}")
                    secret = os.path.basename(b.flag("--tls-cert"))
                    with open(b.secret_files[secret]) as f:
                        names = san_names(f.read())
                    checks.check(host in names, c.where, f"{flag}={target}: {b.where}'s certificate names {sorted(names)}, not {host}")
                if b.flag("--tls-client-ca"):
                    checks.check(c.flag(cert_flag), c.where, f"{b.where} asks for client certificates: give {cert_flag}")
    # Prometheus scrapes every server's --metrics-address, by a name of its service.
    targets = {t for job in prometheus.get("scrape_configs", []) for sc in job.get("static_configs", []) for t in sc.get("targets", [])}
    for c in containers:
        port = port_of(c.flag("--metrics-address"))
        if port:
            checks.check(any(f"{n}:{port}" in targets for n in c.names), c.where,
                         f"deploy/prometheus.yml does not scrape its --metrics-address (:{port})")


# ---- least privilege ----------------------------------------------------------------------------------

# Each process's own private key (make-secrets.sh's NAME.key).
OWN_KEY = {"navchat-sim": "sim.key", "navchat-navigator": "navigator.key", "navchat-guide": "guide.key",
           "navchat-coordinator": "coordinator.key"}


def secrets_made(secrets_dir):
    """name -> value: make-secrets.sh's tokens (the operator's tokens.json, oracle.token), the token key and
    the private keys: everything that must reach only the processes that need it."""
    def read(name):
        with open(os.path.join(secrets_dir, name)) as f:
            return f.read().strip()
    tokens = json.loads(read("tokens.json"))
    out = {"navigator token": tokens["navigator"], "guide token": tokens["guide"], "evaluator token": tokens["evaluator"],
           "admin token": tokens["admin"], "oracle token": read("oracle.token"), "token-key": read("token-key"),
           "game-token-key": read("game-token-key")}
    for key in ("ca.key", "sim.key", "navigator.key", "guide.key", "coordinator.key", "eval.key"):
        out[key] = read(key)
    return out


def needs(c):
    """The secrets (names as in secrets_made) container `c` needs for the command it runs."""
    if c.program == "navchat-sim":
        return {"token-key", "game-token-key", "sim.key"}
    if c.program == "navchat-navigator":
        return {"navigator.key"} | ({"oracle token"} if c.flag("--policy") == "teacher" else set())
    if c.program == "navchat-guide":
        return {"guide.key", "guide token"}
    if c.program == "navchat-coordinator":
        return {"coordinator.key", "navigator token", "game-token-key"}
    if c.program == "navchat" and c.argv[1:2] == ["eval"] and c.argv[2:3] != ["merge"]:
        return {"eval.key", "evaluator token"}
    return set()  # the merge, training


def check_least_privilege(checks, label, containers, given, secrets):
    """`given(c)`: (where, text) for everything container c is given besides its command line and env."""
    for c in containers:
        things = [("its command line", " ".join(c.argv)), ("its env", json.dumps(c.env))] + given(c)
        held = {n for n, v in secrets.items() if any(v in text for _, text in things)}
        for n in sorted(held - needs(c)):
            checks.fail(c.where, f"container {c.name} is given the {n}, which it does not need (in "
                                 f"{', '.join(sorted({w for w, text in things if secrets[n] in text}))})")
        missing = needs(c) - held
        checks.check(not missing, c.where, f"container {c.name} lacks {sorted(missing)}: given {[w for w, _ in things]}")
    print(f"least privilege, {label}: {len(containers)} containers checked", flush=True)


def k8s_given(secret_data):
    def given(c):
        out = []
        for path, m in c.mounts.items():
            for name in m.sources:
                out += [(f"Secret/{name} key {k} at {path}", v) for k, v in secret_data.get(name, {}).items()]
        for name, key in c.secret_env:
            out += [(f"Secret/{name} key {k} in env", v) for k, v in secret_data.get(name, {}).items() if key in (None, k)]
        return out
    return given


def compose_given(c):
    out = []
    for name, path in c.secret_files.items():
        with open(path) as f:
            out.append((f"secret {name} ({os.path.basename(path)})", f.read()))
    return out


def check_secret_files_load(checks, build, secrets_dir):
    """make-secrets.sh's hashed files are ones the servers take: navchat-sim serves on credentials.json and
    token-key, navchat-coordinator on callers.json; and an older folder whose credentials.json holds tokens
    in clear is refused, not silently kept."""
    def serves(program, *args):
        p = subprocess.Popen([os.path.join(build, BINARIES[program]), "--address", "127.0.0.1:0", *args],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = p.stdout.readline()
            return "listening" in line, line or p.stderr.read()[-400:]
        finally:
            p.terminate()
            p.wait(30)
    f = lambda name: os.path.join(secrets_dir, name)
    ok, said = serves("navchat-sim", "--credentials", f("credentials.json"), "--token-key-file", f("token-key"),
                      "--game-token-key-file", f("game-token-key"))
    checks.check(ok, "make-secrets.sh", f"navchat-sim does not serve on its credentials.json: {said}")
    ok, said = serves("navchat-coordinator", "--sim", "127.0.0.1:1", "--navigator", "127.0.0.1:1", "--guide", "127.0.0.1:1",
                      "--navigator-token-file", f("navigator.token"), "--credentials", f("callers.json"),
                      "--game-token-key-file", f("game-token-key"))
    checks.check(ok, "make-secrets.sh", f"navchat-coordinator does not serve on its callers.json: {said}")
    old = tempfile.mkdtemp(prefix="navchat_old_secrets_")
    with open(os.path.join(old, "credentials.json"), "w") as out:
        json.dump({"credentials": [{"name": "eval", "role": "evaluator", "token": "a-token-in-clear"}]}, out)
    r = run(["bash", os.path.join(os.path.dirname(os.path.abspath(__file__)), "k8s", "make-secrets.sh"), old])
    checks.check(r.returncode != 0 and "in clear" in r.stderr, "make-secrets.sh",
                 f"keeps a credentials.json with tokens in clear (exit {r.returncode}: {r.stderr.strip()})")
    shutil.rmtree(old, ignore_errors=True)


# ---- common -------------------------------------------------------------------------------------------

def san_names(pem):
    r = run(["openssl", "x509", "-noout", "-ext", "subjectAltName"], input=pem)
    return set(re.findall(r"DNS:([^,\s]+)", r.stdout))


def check_command(checks, build, c):
    """Runs the command line in check-only mode; True when it parses."""
    program = c.program
    binary = os.path.join(build, BINARIES[program])
    if not checks.check(os.access(binary, os.X_OK), c.where, f"container {c.name}: {binary} is not built"):
        return False
    unresolved = [a for a in c.argv if "$(" in a or "${" in a]
    if not checks.check(not unresolved, c.where, f"container {c.name}: unresolved references {unresolved}"):
        return False
    env = dict(os.environ, **c.env, NAVCHAT_CHECK_FLAGS="1")
    try:
        r = subprocess.run([binary] + c.argv[1:], env=env, capture_output=True, text=True, timeout=60, cwd=tempfile.gettempdir())
    except subprocess.TimeoutExpired:
        checks.fail(c.where, f"container {c.name}: {shlex.join(c.argv)}: did not exit in 60 s (no check-only mode?)")
        return False
    try:
        said = json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {}
    except json.JSONDecodeError:
        said = {}
    ok = r.returncode == 0 and said.get("flags") == "ok" and said.get("program") == program
    return checks.check(ok, c.where, f"container {c.name}: {shlex.join(c.argv)}\n    exit {r.returncode}: "
                        f"{(r.stderr.strip() or r.stdout.strip())[:600]}")


def dockerfile_binaries(path):
    with open(path) as f:
        text = f.read()
    return set(re.findall(r"/build/\w+/(navchat[\w-]*)", text)), "world generate --out /out/opt/navchat/world" in text


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", required=True, help="the CMake build folder")
    ap.add_argument("--repo", required=True, help="the repository root")
    a = ap.parse_args()
    repo, build = os.path.abspath(a.repo), os.path.abspath(a.build)
    deploy = os.path.join(repo, "deploy")
    checks = Checks()
    if not need_tools(checks):
        print(f"deploy manifests: 0 command lines checked, {len(checks.failures)} failed")
        return 1

    r = run(["promtool", "check", "config", os.path.join(deploy, "prometheus.yml")])
    checks.check(r.returncode == 0, "deploy/prometheus.yml", f"promtool: {r.stdout.strip()} {r.stderr.strip()}")
    with open(os.path.join(deploy, "prometheus.yml")) as f:
        prometheus = yaml.safe_load(f)

    tmp = tempfile.mkdtemp(prefix="navchat_deploy_")
    secrets_dir = os.path.join(tmp, "secrets")
    r = run(["bash", os.path.join(deploy, "k8s", "make-secrets.sh"), secrets_dir])
    checks.check(r.returncode == 0, "deploy/k8s/make-secrets.sh", f"failed: {r.stderr.strip()}")

    # Kubernetes: the base, every kustomization below it, and make-secrets.sh's overlay.
    k8s = os.path.join(deploy, "k8s")
    dirs = sorted(root for root, _, files in os.walk(k8s) if "kustomization.yaml" in files)
    rendered = {os.path.relpath(d, repo): kustomize(d, checks) for d in dirs}
    files = {}
    for d in dirs:
        files.update(origins(d, repo))
    overlay = kustomize(secrets_dir, checks) if r.returncode == 0 else []
    for path, docs in list(rendered.items()) + [("make-secrets.sh's overlay", overlay)]:
        print(f"kubectl kustomize {path}: {len(docs)} objects", flush=True)
    base_docs = rendered.get("deploy/k8s", [])
    all_docs = [d for docs in rendered.values() for d in docs]
    _, base_secrets = secret_keys(base_docs)
    for name, values in base_secrets.items():
        checks.check(all("PLACEHOLDER" in v for v in values.values()), f"deploy/k8s: Secret/{name}", "a committed value is not a placeholder")
    overlay_keys, overlay_secrets = secret_keys(overlay)
    checks.check(overlay_secrets.keys() == base_secrets.keys(), "make-secrets.sh's overlay",
                 f"replaces the Secrets {sorted(overlay_secrets)}, the base has {sorted(base_secrets)}")
    for name, values in overlay_secrets.items():
        checks.check(not any("PLACEHOLDER" in v for v in values.values()), f"overlay: Secret/{name}", "still holds a placeholder")
        checks.check(overlay_keys[name] == set(base_secrets.get(name, {})), f"overlay: Secret/{name}",
                     f"keys {sorted(overlay_keys[name])}, the base has {sorted(base_secrets.get(name, {}))}")
    secrets = overlay_keys or secret_keys(all_docs)[0]
    containers = []
    for source, docs in rendered.items():
        containers += k8s_containers(source, docs, secrets, files)
    # The overlay's containers are the base's: its own are read only for the certificates it holds.
    check_k8s_wiring(checks, containers, all_docs + [d for d in overlay if d.get("kind") == "Secret"], overlay_secrets)
    check_jobs(checks, all_docs, containers)
    made = secrets_made(secrets_dir) if os.path.exists(os.path.join(secrets_dir, "tokens.json")) else {}
    if made:
        check_secret_files_load(checks, build, secrets_dir)
    check_least_privilege(checks, "Kubernetes", [c for c in containers if c.program in BINARIES], k8s_given(overlay_secrets), made)
    check_merge(checks, "deploy/k8s/jobs/eval", [c for c in containers if c.flag("--shard")],
                [c for c in containers if c.argv[1:3] == ["eval", "merge"]])

    # compose: refused without NAVCHAT_SECRETS, rendered with it.
    compose = os.path.join(deploy, "compose.yaml")
    env = {k: v for k, v in os.environ.items() if k != "NAVCHAT_SECRETS"}
    r = run(["docker-compose", "-f", compose, "config"], env=env)
    checks.check(r.returncode != 0 and "NAVCHAT_SECRETS" in r.stderr, "deploy/compose.yaml", "renders without NAVCHAT_SECRETS")
    r = run(["docker-compose", "-f", compose, "config"], env=dict(env, NAVCHAT_SECRETS=secrets_dir))
    config = {}
    if checks.check(r.returncode == 0, "deploy/compose.yaml", f"docker-compose config failed: {r.stderr.strip()}"):
        config = yaml.safe_load(r.stdout)
    composed = compose_containers("deploy/compose.yaml", config)
    print(f"docker-compose config deploy/compose.yaml: {len(composed)} services", flush=True)
    check_compose(checks, [c for c in composed if c.program in BINARIES], prometheus)
    check_least_privilege(checks, "compose", [c for c in composed if c.program in BINARIES], compose_given, made)
    check_merge(checks, "deploy/compose.yaml", [c for c in composed if c.flag("--shard")],
                [c for c in composed if c.argv[1:3] == ["eval", "merge"]])

    # Every command line, in check-only mode.
    built, world = dockerfile_binaries(os.path.join(deploy, "container", "Dockerfile"))
    image_paths = IMAGE_PATHS if world else ()
    checked = skipped = 0
    for c in containers + composed:
        if c.program not in BINARIES:
            if checks.check(any(f in c.image for f in FOREIGN_IMAGES), c.where,
                            f"container {c.name}: {c.argv[:1] or 'no command'} is no navchat binary (the image has no ENTRYPOINT)"):
                skipped += 1
            continue
        checks.check(c.program in built, c.where, f"container {c.name}: deploy/container/Dockerfile does not copy {c.program}")
        if not c.names:  # Kubernetes (compose's paths: check_compose)
            check_paths(checks, c, image_paths)
        checked += 1
        if check_command(checks, build, c):
            print(f"ok   {c.where} [{c.name}]: {shlex.join(c.argv)}", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    failed = len(checks.failures)
    print(f"deploy manifests: {checked} command lines checked ({skipped} containers of other images skipped), {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
