"""Agents written in Python, served as navchat's Navigator and Guide services.

    navchat.serve_navigator(policy, "127.0.0.1:0", sim="127.0.0.1:50051")

does what navchat-navigator does around a policy: it checks each request (errors name the RPC and
field), presents its caller's credential to the simulator (so it reaches only the sessions its caller
owns), sends and returns the sessions' signed states (any simulator replica serves them), runs the
rollout loop (up to max_actions actions, the state blob handed back, the state after keep_state_after
actions), answers Describe and gRPC health checks, and serves over TLS or mutual TLS when asked.
docs/python.md has the policy contract."""
import copy
import hashlib
import inspect
import json
import math
import random
import threading
from concurrent import futures
from dataclasses import dataclass, field

import grpc

from navchat import _channel
from navchat._health import health_pb2
from navchat.coordinator import history_name
from navchat.errors import Error
from navchat.simulator import ACTIONS, Simulator, action_of
from navchat.v1 import agents_pb2 as apb
from navchat.v1 import agents_pb2_grpc as apb_grpc

__all__ = ["serve_navigator", "serve_guide", "AgentServer", "EpisodeInfo", "Limits", "NavigatorClient", "GuideClient", "health", "main"]


@dataclass
class Limits:
    """What a request may ask (navchat-navigator's and navchat-guide's defaults)."""
    max_actions: int = 80
    max_utterances: int = 16
    max_turns: int = 64
    max_text_bytes: int = 2000
    sim_timeout: float = 60.0


@dataclass
class EpisodeInfo:
    """What reset() is told of the game: the session, its target object, the dialogue condition
    ("target", "last-qa", "all" or "model"), how many questions the game may still ask."""
    session_id: str
    target: str
    history: str
    questions_left: int = 0
    sample: bool = False
    seed: int = 0
    extra: dict = field(default_factory=dict)


class _Abort(Exception):
    def __init__(self, code, message):
        super().__init__(message)
        self.code, self.message = code, message


def _check_text(name, text, limits, required):
    if required and not text:
        raise _Abort(grpc.StatusCode.INVALID_ARGUMENT, "%s: empty" % name)
    if len(text.encode()) > limits.max_text_bytes:
        raise _Abort(grpc.StatusCode.RESOURCE_EXHAUSTED,
                     "%s: %d bytes, at most %d" % (name, len(text.encode()), limits.max_text_bytes))


def _check_dialogue(rpc, dialogue, limits):
    if len(dialogue) > limits.max_turns:
        raise _Abort(grpc.StatusCode.RESOURCE_EXHAUSTED,
                     "%s: dialogue: %d turns, at most %d" % (rpc, len(dialogue), limits.max_turns))
    for i, t in enumerate(dialogue):
        if t.speaker not in ("navigator", "guide"):
            raise _Abort(grpc.StatusCode.INVALID_ARGUMENT,
                         "%s: dialogue[%d].speaker: %r, expected navigator or guide" % (rpc, i, t.speaker))
        _check_text("%s: dialogue[%d].message" % (rpc, i), t.message, limits, False)


def _check_count(rpc, n, limits):
    if n < 0 or n > limits.max_utterances:
        raise _Abort(grpc.StatusCode.INVALID_ARGUMENT, "%s: n = %d, expected 0..%d" % (rpc, n, limits.max_utterances))


class _Callers:
    """The credentials file (the simulator's format) the server checks its callers against, or None."""

    def __init__(self, path):
        self.by_token, self.by_hash = None, {}
        if path:
            with open(path) as f:
                creds = json.load(f).get("credentials", [])
            # Each entry names its token itself ("token") or by its SHA-256 ("token_sha256", hex).
            self.by_token = {c["token"]: (c["name"], c["role"]) for c in creds if "token" in c}
            self.by_hash = {c["token_sha256"]: (c["name"], c["role"]) for c in creds if "token_sha256" in c}

    def lookup(self, token):
        who = self.by_token.get(token)
        if who is None and self.by_hash:
            who = self.by_hash.get(hashlib.sha256(token.encode()).hexdigest())
        return who

    def token(self, context, rpc, roles):
        auth = dict(context.invocation_metadata()).get("authorization", "")
        if not auth.startswith("Bearer ") or not auth[len("Bearer "):]:
            raise _Abort(grpc.StatusCode.UNAUTHENTICATED,
                         "%s: no bearer token (the agent reaches the simulator with its caller's credential)" % rpc)
        token = auth[len("Bearer "):]
        # A game token (the coordinator's, for one game's sessions only) is signed with the game-token key,
        # which an agent does not hold: the simulator checks it on the call's first use.
        if token.startswith("g1."):
            return token
        if self.by_token is not None:
            who = self.lookup(token)
            if who is None:
                raise _Abort(grpc.StatusCode.UNAUTHENTICATED, "%s: unknown credential" % rpc)
            if who[1] != "admin" and who[1] not in roles:
                raise _Abort(grpc.StatusCode.PERMISSION_DENIED,
                             "%s needs the %s role; the credential %s has role %s" % (rpc, " or ".join(roles), who[0], who[1]))
        return token


def _guarded(rpc, context, body):
    try:
        return body()
    except _Abort as a:
        context.abort(a.code, a.message)
    except Error as e:  # the simulator refused: its code, the message naming who asked
        context.abort(e.code, "%s: simulator: %s" % (rpc, e.details))
    except ValueError as e:  # the policy gave something that is not an action
        context.abort(grpc.StatusCode.INTERNAL, "%s: policy: %s" % (rpc, e))
    except Exception as e:  # noqa: BLE001 - a policy's exception fails its call, not the server
        context.abort(grpc.StatusCode.INTERNAL, "%s: policy: %s: %s" % (rpc, type(e).__name__, e))


def _sample(log_probs, rng):
    """An index drawn from log-probabilities (normalised here)."""
    top = max(log_probs)
    weights = [math.exp(lp - top) if lp != float("-inf") else 0.0 for lp in log_probs]
    return rng.choices(range(len(log_probs)), weights=weights)[0]


def _dialogue(turns):
    return [(t.speaker, t.message) for t in turns]


class _Navigator(apb_grpc.NavigatorServicer):
    def __init__(self, policy, channel, callers, limits, name, questioner):
        self.policy, self.channel, self.callers, self.limits = policy, channel, callers, limits
        self.info = apb.AgentInfo(kind="navigator", policy=name, questioner=questioner, build="python")
        self.has_log_probs = callable(getattr(policy, "log_probs", None))
        ask = getattr(policy, "ask", None)
        self.ask = ask if callable(ask) else None
        self.ask_takes_n = self.ask is not None and "n" in inspect.signature(ask).parameters

    def Describe(self, request, context):
        return self.info

    def _sim(self, token, session_id, session_state):
        sim = Simulator(channel=self.channel, token=token, keep_states=bool(session_state),
                        timeout=self.limits.sim_timeout)
        sim.remember(session_id, session_state)
        return sim

    def Ask(self, request, context):
        def body():
            if not request.session_id:
                raise _Abort(grpc.StatusCode.INVALID_ARGUMENT, "Ask: session_id: empty")
            _check_text("Ask: target", request.target, self.limits, True)
            _check_count("Ask", request.n, self.limits)
            token = self.callers.token(context, "Ask", ("navigator",))
            n = request.n or 1
            obs = self._sim(token, request.session_id, request.session_state).observe(request.session_id)
            out = apb.AskResponse()
            if self.ask is None:
                texts = [("where should I go?", 0.0)] * n
            else:
                kw = {"n": n} if self.ask_takes_n else {}
                got = self.ask(obs, request.target, request.turn, **kw)
                if isinstance(got, str):
                    texts = [(got, 0.0)] * n
                else:
                    texts = [(t, 0.0) if isinstance(t, str) else (t[0], float(t[1])) for t in got][:n]
            for text, lp in texts:
                out.questions.add(text=text, log_prob=lp)
            return out
        return _guarded("Ask", context, body)

    def Rollout(self, request, context):
        def body():
            lim = self.limits
            if not request.session_id:
                raise _Abort(grpc.StatusCode.INVALID_ARGUMENT, "Rollout: session_id: empty")
            if not 1 <= request.max_actions <= lim.max_actions:
                raise _Abort(grpc.StatusCode.INVALID_ARGUMENT,
                             "Rollout: max_actions = %d, expected 1..%d" % (request.max_actions, lim.max_actions))
            if not 0 <= request.keep_state_after <= request.max_actions:
                raise _Abort(grpc.StatusCode.INVALID_ARGUMENT,
                             "Rollout: keep_state_after = %d, expected 0..max_actions" % request.keep_state_after)
            _check_text("Rollout: target", request.target, lim, True)
            _check_dialogue("Rollout", request.dialogue, lim)
            if request.history not in apb.HistoryCondition.values():
                raise _Abort(grpc.StatusCode.INVALID_ARGUMENT,
                             "Rollout: history: %d is not a condition" % request.history)
            policy = copy.copy(self.policy)
            get_state = getattr(policy, "get_state", None)
            set_state = getattr(policy, "set_state", None)
            if request.state and not callable(set_state) and request.state != b"python":
                raise _Abort(grpc.StatusCode.INVALID_ARGUMENT, "Rollout: state: not this navigator's state blob")
            token = self.callers.token(context, "Rollout", ("navigator",))
            sim = self._sim(token, request.session_id, request.session_state)
            obs = sim.observe(request.session_id)
            if obs.stopped:
                raise _Abort(grpc.StatusCode.FAILED_PRECONDITION, "Rollout: session %s has stopped" % request.session_id)
            episode = EpisodeInfo(request.session_id, request.target, history_name(request.history),
                                  request.questions_left, request.sample, request.seed)
            policy.reset(episode, _dialogue(request.dialogue))
            if request.state and callable(set_state):
                try:
                    set_state(request.state)
                except Exception as e:  # noqa: BLE001
                    raise _Abort(grpc.StatusCode.INVALID_ARGUMENT, "Rollout: state: %s" % e) from None
            rng = random.Random(request.seed)
            out = apb.RolloutResponse()
            for k in range(request.max_actions):
                if not context.is_active():
                    raise _Abort(grpc.StatusCode.CANCELLED, "Rollout: cancelled by the caller")
                if self.has_log_probs:
                    lps = list(policy.log_probs(obs))
                    if len(lps) != len(ACTIONS):
                        raise ValueError("log_probs gave %d values, expected %d (%s)" % (len(lps), len(ACTIONS), ", ".join(ACTIONS)))
                    if not obs.navigable:  # forward cannot move: masked and the rest renormalised, as C++'s learned navigator does
                        lps[4] = float("-inf")
                        top = max(lps)
                        norm = top + math.log(sum(math.exp(lp - top) for lp in lps if lp != float("-inf")))
                        lps = [lp - norm for lp in lps]
                    i = _sample(lps, rng) if request.sample else max(range(len(lps)), key=lambda j: lps[j])
                    action, lp = i + 1, float(lps[i])
                else:
                    got = policy.act(obs)
                    action, lp = (got, 0.0) if not isinstance(got, tuple) else (got[0], float(got[1]))
                    action = action_of(action, "act() returned")
                obs = sim.act(request.session_id, action)
                out.actions.append(action)
                out.log_probs.append(lp)
                out.observations.add().CopyFrom(obs)
                if request.keep_state_after and k + 1 == request.keep_state_after:
                    out.kept_state = bytes(get_state()) if callable(get_state) else b"python"
                if obs.stopped:
                    break
            out.stopped = obs.stopped
            out.state = bytes(get_state()) if callable(get_state) else b"python"
            return out
        return _guarded("Rollout", context, body)


class _Guide(apb_grpc.GuideServicer):
    def __init__(self, policy, channel, callers, limits, name, guide_token):
        self.policy, self.channel, self.callers, self.limits = policy, channel, callers, limits
        self.guide_token = guide_token
        self.info = apb.AgentInfo(kind="guide", policy=name, build="python")
        self.takes_n = "n" in inspect.signature(policy.answer).parameters

    def Describe(self, request, context):
        return self.info

    def Answer(self, request, context):
        def body():
            lim = self.limits
            if not request.session_id:
                raise _Abort(grpc.StatusCode.INVALID_ARGUMENT, "Answer: session_id: empty")
            _check_text("Answer: question", request.question, lim, True)
            _check_text("Answer: target", request.target, lim, True)
            _check_count("Answer", request.n, lim)
            _check_dialogue("Answer", request.dialogue, lim)
            token = self.callers.token(context, "Answer", ("navigator",))
            # The caller must be able to observe the session (its owner): only it hears its guide.
            caller = Simulator(channel=self.channel, token=token, keep_states=bool(request.session_state),
                               timeout=lim.sim_timeout)
            caller.remember(request.session_id, request.session_state)
            obs = caller.observe(request.session_id)
            guide = Simulator(channel=self.channel, token=self.guide_token, keep_states=bool(request.session_state),
                              timeout=lim.sim_timeout)
            guide.remember(request.session_id, caller.state_of(request.session_id))
            view = guide.planner_view(request.session_id)
            n = request.n or 1
            kw = {"n": n} if self.takes_n else {}
            got = self.policy.answer(request.question, view, obs, request.target, _dialogue(request.dialogue), **kw)
            texts = [(got, 0.0)] * n if isinstance(got, str) else \
                [(t, 0.0) if isinstance(t, str) else (t[0], float(t[1])) for t in got][:n]
            out = apb.AnswerResponse()
            for text, lp in texts:
                out.answers.add(text=text, log_prob=lp)
            return out
        return _guarded("Answer", context, body)


class _Health:
    """grpc.health.v1.Health: SERVING while the server runs, NOT_SERVING once it stops."""

    def __init__(self):
        self.stopping = threading.Event()

    def _status(self):
        return health_pb2.HealthCheckResponse(
            status=health_pb2.HealthCheckResponse.NOT_SERVING if self.stopping.is_set()
            else health_pb2.HealthCheckResponse.SERVING)

    def check(self, request, context):
        return self._status()

    def watch(self, request, context):
        yield self._status()
        while context.is_active() and not self.stopping.wait(0.5):
            pass
        yield self._status()

    def handler(self):
        return grpc.method_handlers_generic_handler("grpc.health.v1.Health", {
            "Check": grpc.unary_unary_rpc_method_handler(
                self.check, request_deserializer=health_pb2.HealthCheckRequest.FromString,
                response_serializer=health_pb2.HealthCheckResponse.SerializeToString),
            "Watch": grpc.unary_stream_rpc_method_handler(
                self.watch, request_deserializer=health_pb2.HealthCheckRequest.FromString,
                response_serializer=health_pb2.HealthCheckResponse.SerializeToString)})


class AgentServer:
    """A running agent server: `address` ("127.0.0.1:PORT" as bound), stop(grace), wait()."""

    def __init__(self, server, address, health):
        self.server, self.address, self._health = server, address, health

    def stop(self, grace=5.0):
        """Reports NOT_SERVING, refuses new calls, gives those in flight `grace` seconds."""
        self._health.stopping.set()
        self.server.stop(grace).wait()

    def wait(self):
        self.server.wait_for_termination()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop(1.0)


def _start(add, address, threads, tls_cert, tls_key, tls_client_ca):
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=threads), options=_channel.CHANNEL_OPTIONS)
    add(server)
    health = _Health()
    server.add_generic_rpc_handlers((health.handler(),))
    creds = _channel.server_credentials(tls_cert, tls_key, tls_client_ca)
    port = server.add_secure_port(address, creds) if creds else server.add_insecure_port(address)
    if port == 0:
        raise ValueError("address %r: cannot listen there" % (address,))
    server.start()
    host = address.rsplit(":", 1)[0]
    return AgentServer(server, "%s:%d" % (host, port), health)


def serve_navigator(policy, address="127.0.0.1:0", sim=None, *, name=None, questioner="python", credentials=None,
                    sim_tls_ca=None, sim_tls_cert=None, sim_tls_key=None, tls_cert=None, tls_key=None,
                    tls_client_ca=None, threads=32, limits=None):
    """Serves `policy` as a navchat Navigator at `address` against the simulator at `sim`; returns the
    running AgentServer (its `address` is the bound one: "127.0.0.1:0" picks a free port).

    The policy: reset(episode: EpisodeInfo, dialogue: [(speaker, text)]) before a rollout's first action,
    then act(observation) -> action ("forward", ..., or its number; or (action, log_prob)) for each action,
    or instead log_probs(observation) -> six log-probabilities (left, right, up, down, forward, stop), from
    which the package takes the argmax, or samples when the caller asks (RMM branches), and reports the
    chosen action's log-probability. Optionally ask(observation, target, turn[, n]) -> question(s), and
    get_state() -> bytes / set_state(bytes) for a recurrent state the caller hands back. Each call works
    on a shallow copy of `policy` (copy.copy): attributes set in reset/act are that call's own, objects
    it refers to (a model) are shared. `credentials`: the simulator's credentials file, to check callers
    here too; tls_*: serve over TLS (mutual with tls_client_ca); sim_tls_*: reach the simulator so."""
    if sim is None:
        raise ValueError("serve_navigator: sim: the simulator's address (HOST:PORT)")
    for need in ("reset",):
        if not callable(getattr(policy, need, None)):
            raise ValueError("serve_navigator: policy %r has no %s(episode, dialogue) method" % (policy, need))
    if not callable(getattr(policy, "act", None)) and not callable(getattr(policy, "log_probs", None)):
        raise ValueError("serve_navigator: policy %r has neither act(observation) nor log_probs(observation)" % (policy,))
    channel = _channel.make_channel(sim, sim_tls_ca, sim_tls_cert, sim_tls_key)
    svc = _Navigator(policy, channel, _Callers(credentials), limits or Limits(),
                     name or "python:" + type(policy).__name__, questioner)
    return _start(lambda s: apb_grpc.add_NavigatorServicer_to_server(svc, s), address, threads, tls_cert, tls_key,
                  tls_client_ca)


def serve_guide(policy, address="127.0.0.1:0", sim=None, *, token=None, token_file=None, name=None, credentials=None,
                sim_tls_ca=None, sim_tls_cert=None, sim_tls_key=None, tls_cert=None, tls_key=None, tls_client_ca=None,
                threads=32, limits=None):
    """Serves `policy` as a navchat Guide: answer(question, planner_view, observation, target, dialogue[, n])
    -> answer(s). The planner view (PlannerViewResponse: path, steps) is read with the guide's own
    credential (`token` or `token_file`, navchat up's guide.token), after the caller's credential has
    observed the session (so only its owner hears the answers)."""
    if sim is None:
        raise ValueError("serve_guide: sim: the simulator's address (HOST:PORT)")
    if not callable(getattr(policy, "answer", None)):
        raise ValueError("serve_guide: policy %r has no answer(question, planner_view, observation, target, dialogue)" % (policy,))
    guide_token = _channel.read_token(token, token_file, "guide")
    if not guide_token:
        raise ValueError("serve_guide: token or token_file: the guide's credential (it reads the planner view)")
    channel = _channel.make_channel(sim, sim_tls_ca, sim_tls_cert, sim_tls_key)
    svc = _Guide(policy, channel, _Callers(credentials), limits or Limits(), name or "python:" + type(policy).__name__,
                 guide_token)
    return _start(lambda s: apb_grpc.add_GuideServicer_to_server(svc, s), address, threads, tls_cert, tls_key,
                  tls_client_ca)


def main(policy, kind="navigator", argv=None, description=None):
    """A command line for an agent script: --address, --sim, --credentials, TLS flags (and --token-file
    for a guide); prints {"listening": "HOST:PORT"} once serving, as navchat's servers do, and stops on
    SIGTERM or Ctrl-C."""
    import argparse
    import signal
    import sys

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--address", default="127.0.0.1:0", help="where to listen (port 0: any free one)")
    ap.add_argument("--sim", required=True, help="the simulator, HOST:PORT")
    ap.add_argument("--credentials", help="the simulator's credentials file: check callers here too")
    ap.add_argument("--tls-cert"), ap.add_argument("--tls-key"), ap.add_argument("--tls-client-ca")
    ap.add_argument("--sim-tls-ca"), ap.add_argument("--sim-tls-client-cert"), ap.add_argument("--sim-tls-client-key")
    if kind == "guide":
        ap.add_argument("--token-file", required=True, help="the guide's credential (navchat up's guide.token)")
    a = ap.parse_args(argv)
    common = dict(credentials=a.credentials, tls_cert=a.tls_cert, tls_key=a.tls_key, tls_client_ca=a.tls_client_ca,
                  sim_tls_ca=a.sim_tls_ca, sim_tls_cert=a.sim_tls_client_cert, sim_tls_key=a.sim_tls_client_key)
    if kind == "guide":
        server = serve_guide(policy, a.address, a.sim, token_file=a.token_file, **common)
    else:
        server = serve_navigator(policy, a.address, a.sim, **common)
    done = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: done.set())
    print(json.dumps({"listening": server.address}), flush=True)
    done.wait()
    server.stop(5.0)
    sys.exit(0)


class NavigatorClient:
    """A client of any navchat Navigator service (C++ or Python) under a navigator credential. Methods
    take the request's fields as keywords and raise navchat.Error ("Navigator.<Rpc>", code, field)."""

    def __init__(self, address, token=None, token_file=None, *, channel=None, timeout=60.0):
        self.channel = channel or _channel.make_channel(address)
        self.stub = apb_grpc.NavigatorStub(self.channel)
        self.md = _channel.metadata(_channel.read_token(token, token_file, "navigator"))
        self.timeout = timeout

    def describe(self):
        return _channel.call("Navigator.Describe", self.stub.Describe, apb.DescribeRequest(), self.md, self.timeout)

    def ask(self, **fields):
        return _channel.call("Navigator.Ask", self.stub.Ask, apb.AskRequest(**fields), self.md, self.timeout)

    def rollout(self, **fields):
        return _channel.call("Navigator.Rollout", self.stub.Rollout, apb.RolloutRequest(**fields), self.md, self.timeout)


class GuideClient:
    """A client of any navchat Guide service under a navigator credential (the session's owner)."""

    def __init__(self, address, token=None, token_file=None, *, channel=None, timeout=60.0):
        self.channel = channel or _channel.make_channel(address)
        self.stub = apb_grpc.GuideStub(self.channel)
        self.md = _channel.metadata(_channel.read_token(token, token_file, "navigator"))
        self.timeout = timeout

    def describe(self):
        return _channel.call("Guide.Describe", self.stub.Describe, apb.DescribeRequest(), self.md, self.timeout)

    def answer(self, **fields):
        return _channel.call("Guide.Answer", self.stub.Answer, apb.AnswerRequest(**fields), self.md, self.timeout)


def health(address, service="", timeout=5.0):
    """grpc.health.v1 Check of any navchat server: "SERVING", "NOT_SERVING", ..."""
    ch = _channel.make_channel(address)
    try:
        check = ch.unary_unary("/grpc.health.v1.Health/Check",
                               request_serializer=health_pb2.HealthCheckRequest.SerializeToString,
                               response_deserializer=health_pb2.HealthCheckResponse.FromString)
        r = _channel.call("Health.Check", check, health_pb2.HealthCheckRequest(service=service), (), timeout)
        return health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)
    finally:
        ch.close()
