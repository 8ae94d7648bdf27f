"""The simulator service (navchat-sim) from Python: episodes, sessions, observe and act (one or many
sessions a call), fork, close, the guide's planner view, scoring in an evaluation run, export and
resume, and client-held session states (any replica serves any session)."""
from navchat import _channel
from navchat.errors import Error, code_of
from navchat.v1 import simulator_pb2 as pb
from navchat.v1 import simulator_pb2_grpc as pb_grpc

__all__ = ["Simulator", "ACTIONS", "action_of", "action_name"]

# Action names as the CLI spells them (navchat walk --actions), in proto order from ACTION_LEFT = 1.
ACTIONS = ("left", "right", "up", "down", "forward", "stop")
_BY_NAME = {n: i + 1 for i, n in enumerate(ACTIONS)}


def action_of(action, where="action"):
    """A navchat.v1.Action number from a name ("forward"), a proto enum name ("ACTION_FORWARD") or a
    number 1..6. ValueError naming `where` and what was given otherwise."""
    if isinstance(action, bool):
        raise ValueError("%s: %r is not an action" % (where, action))
    if isinstance(action, int):
        if 1 <= action <= len(ACTIONS):
            return action
        raise ValueError("%s: %d, expected 1..%d (%s)" % (where, action, len(ACTIONS), ", ".join(ACTIONS)))
    if isinstance(action, str):
        name = action.lower()
        if name.startswith("action_"):
            name = name[len("action_"):]
        if name in _BY_NAME:
            return _BY_NAME[name]
    raise ValueError("%s: %r, expected one of %s" % (where, action, ", ".join(ACTIONS)))


def action_name(number):
    return ACTIONS[number - 1] if 1 <= number <= len(ACTIONS) else "unspecified"


class Simulator:
    """A client of one simulator (or a round_robin of replicas) under one credential.

    With `keep_states` (the default) it keeps each session's signed state (Observation.state) and sends
    it with every call on that session, as the C++ SimClient does: any replica sharing the token key
    serves it, and such sessions count in no per-credential limit. Every method raises navchat.Error
    ("Simulator.<Rpc>", code, field) when the server refuses, and ValueError for arguments it cannot send.
    Thread-safe for calls on different sessions."""

    def __init__(self, address=None, token=None, token_file=None, *, role="navigator", channel=None,
                 keep_states=True, timeout=30.0, tls_ca=None, tls_cert=None, tls_key=None):
        self.token = _channel.read_token(token, token_file, role)
        self.channel = channel or _channel.make_channel(address, tls_ca, tls_cert, tls_key)
        self.stub = pb_grpc.SimulatorStub(self.channel)
        self.keep_states = keep_states
        self.timeout = timeout
        self.max_batch = 256  # navchat-sim's --max-batch default: Close's ids per call
        self.states = {}
        self.md = _channel.metadata(self.token, keep_states)

    # -- helpers ------------------------------------------------------------------------------------
    def _call(self, name, request, timeout=None):
        return _channel.call("Simulator." + name, getattr(self.stub, name), request, self.md, timeout or self.timeout)

    def _seen(self, obs):
        if self.keep_states and obs.state:
            self.states[obs.session_id] = obs.state
        return obs

    def state_of(self, session_id):
        """The session's last signed state this client saw ("" when none)."""
        return self.states.get(session_id, "")

    def remember(self, session_id, state):
        """Takes a session's signed state from elsewhere (an agent call's session_state)."""
        if state:
            self.states[session_id] = state

    @staticmethod
    def _id(session_id, where):
        if not isinstance(session_id, str) or not session_id:
            raise ValueError("%s: session_id %r: expected a non-empty string" % (where, session_id))
        return session_id

    # -- the service --------------------------------------------------------------------------------
    def list_scenes(self):
        return list(self._call("ListScenes", pb.ListScenesRequest()).scenes)

    def list_episodes(self, split=""):
        """Every episode of `split` ("" for all), all pages, in the server's order (public fields only)."""
        return _channel.all_pages(
            lambda token: self._call("ListEpisodes", pb.ListEpisodesRequest(split=split, page_token=token)), "episodes")

    def start(self, episode_id, guide="", run_id=""):
        """A new session at the episode's start: its first Observation."""
        if not isinstance(episode_id, str) or not episode_id:
            raise ValueError("Simulator.start: episode_id %r: expected a non-empty string" % (episode_id,))
        r = self._call("StartSession", pb.StartSessionRequest(episode_id=episode_id, guide=guide, run_id=run_id))
        return self._seen(r.observation)

    def observe(self, session_id):
        sid = self._id(session_id, "Simulator.observe")
        return self._seen(self._call("Observe", pb.ObserveRequest(session_id=sid, state=self.state_of(sid))).observation)

    def act(self, session_id, action):
        """One action ("forward", "left", ..., or its number): the Observation after it."""
        sid = self._id(session_id, "Simulator.act")
        a = action_of(action, "Simulator.act: action")
        return self._seen(self._call("Act", pb.ActRequest(session_id=sid, action=a, state=self.state_of(sid))).observation)

    def act_batch(self, actions, raise_errors=True):
        """One action on each of many sessions in one call: `actions` is a list of (session_id, action).
        Returns one Observation per item; an item the server refused raises navchat.Error with `item`
        its index (the other items are applied), or with raise_errors=False is that Error in the list."""
        req = pb.ActBatchRequest()
        for i, (sid, a) in enumerate(actions):
            self._id(sid, "Simulator.act_batch[%d]" % i)
            req.acts.add(session_id=sid, action=action_of(a, "Simulator.act_batch[%d]: action" % i), state=self.state_of(sid))
        results = self._call("ActBatch", req).results
        out, first = [], None
        for i, r in enumerate(results):
            if r.code:
                e = Error("Simulator.ActBatch", code_of(r.code), r.error, item=i)
                first = first or e
                out.append(e)
            else:
                out.append(self._seen(r.observation))
        if first is not None and raise_errors:
            raise first
        return out

    def fork(self, session_id, count=1):
        """`count` independent copies of the session (same owner and guide): their Observations."""
        sid = self._id(session_id, "Simulator.fork")
        r = self._call("Fork", pb.ForkRequest(session_id=sid, count=count, state=self.state_of(sid)))
        return [self._seen(o) for o in r.observations]

    def close(self, session_ids):
        """Closes sessions (a list, or one id; sent max_batch, 256, at a time); the number closed."""
        ids = [session_ids] if isinstance(session_ids, str) else list(session_ids)
        n = 0
        for k in range(0, len(ids), self.max_batch):  # the server takes at most --max-batch ids a call
            n += self._call("Close", pb.CloseRequest(session_ids=ids[k:k + self.max_batch])).closed
        for sid in ids:
            self.states.pop(sid, None)
        return n

    def planner_view(self, session_id, hops=0):
        """A guide's view (a guide the session names, or an admin): the next <= 5 hops."""
        sid = self._id(session_id, "Simulator.planner_view")
        return self._call("PlannerView", pb.PlannerViewRequest(session_id=sid, hops=hops, state=self.state_of(sid)))

    def score(self, session_id):
        """An evaluator's Score of the session (on a hidden split: an ended root session of its run, once)."""
        sid = self._id(session_id, "Simulator.score")
        return self._call("Score", pb.ScoreRequest(session_id=sid, state=self.state_of(sid))).score

    def create_run(self, split, max_actions=0):
        """An evaluator's evaluation run of `split`: the Run (its run_id goes into start(run_id=...))."""
        return self._call("CreateRun", pb.CreateRunRequest(split=split, max_actions=max_actions))

    def export(self, session_id, close=False):
        """The session as a signed token (ExportSessionResponse: token, expires_unix)."""
        sid = self._id(session_id, "Simulator.export")
        return self._call("ExportSession", pb.ExportSessionRequest(session_id=sid, close=close, state=self.state_of(sid)))

    def resume(self, token):
        return self._seen(self._call("ResumeSession", pb.ResumeSessionRequest(token=token)).observation)

    def load_episodes(self, split, json_text, hidden=False):
        """Admin: a CVDN or NDH file's text as a new split; the number of episodes."""
        return self._call("LoadEpisodes", pb.LoadEpisodesRequest(split=split, json=json_text, hidden=hidden)).episodes

    def close_channel(self):
        self.channel.close()
