"""A gym-style environment over navchat simulator sessions (no gym needed; the same call shapes).

    env = NavEnv(Simulator(addr, token_file="logs/tokens.json"), split="val_seen",
                 scorer=Simulator(addr, token_file="logs/tokens.json", role="evaluator"))
    obs, info = env.reset()
    obs, reward, terminated, truncated, info = env.step("forward")

Observation: the simulator's navchat.v1.Observation (viewpoint, heading and elevation in radians,
view_index = heading step + 12 * elevation level, navigable: [NavigableViewpoint(viewpoint, rel_heading,
rel_elevation, distance)], steps, stopped); `observation_dict(obs)` turns it into plain Python.
Action: an index 0..5 into ACTIONS (left, right, up, down, forward, stop), or the name. `step(("ask",
question))` asks the guide instead of acting: no action is spent, the answer is in info["answer"] and in
info["dialogue"].

Reward: the step's goal progress (metres of shortest-path distance to the goal gained), from the
simulator's Score under an evaluator credential (`scorer`) — only where the split allows it: a hidden
split's goals never leave the server, so there the reward is 0.0 at every step and info["reward"] says
"unavailable: hidden split"; with `run` (an evaluation run of that split) its one score per episode
comes at the end, in info["score"]. reward="end" gives the episode's whole goal progress at its last
step (one Score a game instead of one a step: the same return); reward=None never scores."""
from navchat.errors import Error
from navchat.simulator import ACTIONS, action_of

__all__ = ["NavEnv", "VecNavEnv", "observation_dict", "ACTION_SPACE", "OBSERVATION_SPACE"]

ACTION_SPACE = {"type": "Discrete", "n": len(ACTIONS), "names": ACTIONS}
OBSERVATION_SPACE = {
    "viewpoint": "str: the viewpoint id",
    "heading": "float: radians, 0 = +y, clockwise, a multiple of 30 degrees",
    "elevation": "float: radians, -30, 0 or +30 degrees",
    "view_index": "int 0..35: heading step + 12 * elevation level",
    "navigable": "list of (viewpoint, rel_heading, rel_elevation, distance): what forward can reach, nearest the centre first",
    "steps": "int: actions so far, stop included",
    "stopped": "bool",
}


def observation_dict(obs):
    """A navchat.v1.Observation as plain Python (OBSERVATION_SPACE's keys)."""
    return {"viewpoint": obs.viewpoint, "heading": obs.heading, "elevation": obs.elevation,
            "view_index": obs.view_index, "steps": obs.steps, "stopped": obs.stopped,
            "navigable": [(n.viewpoint, n.rel_heading, n.rel_elevation, n.distance) for n in obs.navigable]}


def _action(a, where):
    if isinstance(a, int) and not isinstance(a, bool):
        if not 0 <= a < len(ACTIONS):
            raise ValueError("%s: action %d, expected 0..%d (%s)" % (where, a, len(ACTIONS) - 1, ", ".join(ACTIONS)))
        return a + 1
    return action_of(a, where + ": action")


class _Episodes:
    """The episodes a reset plays, in the split's order (round and round), or one asked for."""

    def __init__(self, sim, split, episodes):
        self.list = list(episodes) if episodes is not None else sim.list_episodes(split)
        if not self.list:
            raise ValueError("split %r: no episodes" % (split,))
        self.by_id = {e.episode_id: e for e in self.list}
        self.next = 0

    def pick(self, episode_id=None):
        if episode_id is not None:
            if episode_id not in self.by_id:
                raise ValueError("reset: episode_id %r is not among the environment's %d episodes" % (episode_id, len(self.list)))
            return self.by_id[episode_id]
        ep = self.list[self.next % len(self.list)]
        self.next += 1
        return ep


class NavEnv:
    """One simulator session at a time. `sim`: a navchat.Simulator under a navigator credential;
    `split` or `episodes` (Episode messages) say what reset() plays; `scorer`: a Simulator under an
    evaluator credential, for rewards; `guide`: a callable (question, observation, episode) -> answer,
    or a navchat Guide service's address (answered under `sim`'s credential, for sessions started with
    guide=`guide_name`); `run`: an evaluation run (Run or run_id) the sessions belong to; `max_steps`:
    actions before the episode is truncated."""

    def __init__(self, sim, split="", episodes=None, scorer=None, guide=None, guide_name="guide", run=None,
                 reward="step", max_steps=80):
        if reward not in ("step", "end", None):
            raise ValueError("reward %r: expected 'step', 'end' or None" % (reward,))
        self.sim, self.scorer, self.reward_mode, self.max_steps = sim, scorer, reward, max_steps
        self.split = split
        self.episodes = _Episodes(sim, split, episodes)
        self.guide_name = guide_name
        self.run_id = getattr(run, "run_id", run) or ""
        self.hidden = bool(getattr(run, "hidden", False))
        self._guide = self._make_guide(guide)
        self.session = self.episode = self.obs = None
        self.gp = 0.0
        self.dialogue = []
        self.action_space, self.observation_space = ACTION_SPACE, OBSERVATION_SPACE

    def _make_guide(self, guide):
        if guide is None or callable(guide):
            return guide
        from navchat import _channel
        from navchat.v1 import agents_pb2 as apb
        from navchat.v1 import agents_pb2_grpc as apb_grpc
        stub = apb_grpc.GuideStub(_channel.make_channel(guide))

        def ask(question, obs, episode):
            req = apb.AnswerRequest(session_id=obs.session_id, target=episode.target, question=question, n=1,
                                    session_state=self.sim.state_of(obs.session_id))
            for speaker, text in self.dialogue:
                req.dialogue.add(speaker=speaker, message=text)
            r = _channel.call("Guide.Answer", stub.Answer, req, self.sim.md, self.sim.timeout)
            return r.answers[0].text if r.answers else ""
        return ask

    def _close(self):
        if self.session is not None:
            try:
                self.sim.close([self.session])
            except Error:
                pass
            self.session = None

    def reset(self, seed=None, options=None):
        """Closes the last session and starts the next episode (options={"episode_id": ID} picks one):
        (observation, info) with info {"episode": Episode, "session_id", "run_id"}."""
        self._close()
        self.episode = self.episodes.pick((options or {}).get("episode_id"))
        self.obs = self.sim.start(self.episode.episode_id, guide=self.guide_name if self._guide else "", run_id=self.run_id)
        self.session, self.gp, self.dialogue = self.obs.session_id, 0.0, []
        return self.obs, {"episode": self.episode, "session_id": self.session, "run_id": self.run_id}

    def _score(self):
        try:
            return self.scorer.score(self.session)
        except Error as e:
            if (e.code.name == "PERMISSION_DENIED" and ("hidden" in e.details or "run" in e.details)) or \
                    (e.code.name == "FAILED_PRECONDITION" and self.run_id):
                self.hidden = True
                return None
            raise

    def ask(self, question):
        """The guide's answer to `question` at the current view (no action spent)."""
        if self._guide is None:
            raise ValueError("ask: this environment has no guide (NavEnv(guide=...))")
        answer = self._guide(question, self.obs, self.episode)
        self.dialogue += [("navigator", question), ("guide", answer)]
        return answer

    def step(self, action):
        """One action (an index into ACTIONS or its name), or ("ask", question): (observation, reward,
        terminated, truncated, info). terminated: the navigator stopped; truncated: max_steps actions."""
        if self.session is None:
            raise ValueError("step: call reset() first (or again, after an episode ended)")
        if isinstance(action, tuple) and action and action[0] == "ask":
            answer = self.ask(action[1])
            return self.obs, 0.0, False, False, {"answer": answer, "dialogue": list(self.dialogue)}
        a = _action(action, "NavEnv.step")
        self.obs = self.sim.act(self.session, a)
        terminated = self.obs.stopped
        truncated = not terminated and self.obs.steps >= self.max_steps
        info = {"dialogue": list(self.dialogue)}
        reward = 0.0
        ended = terminated or truncated
        if ended and self.run_id and self.scorer is not None:
            # A run's session is scored once, after it has ended: on a hidden split that is all there is.
            try:
                s = self.scorer.score(self.session)
                info["score"] = s
                if not self.hidden and self.reward_mode:
                    reward, self.gp = s.goal_progress - self.gp, s.goal_progress
            except Error as e:
                info["score_error"] = str(e)
        elif self.scorer is not None and self.reward_mode and (self.reward_mode == "step" or ended) and not self.hidden:
            s = self._score()
            if s is not None:
                reward, self.gp = s.goal_progress - self.gp, s.goal_progress
        if self.hidden:
            info["reward"] = "unavailable: hidden split (scores only through an evaluation run, once, at the end)"
        if ended:
            info["episode"] = self.episode
            self._close()
        return self.obs, reward, terminated, truncated, info

    def close(self):
        self._close()


class VecNavEnv:
    """`n` sessions stepped together, one ActBatch call a step (gym's vector-env shape, auto-resetting:
    an episode that ends is followed at once by the next, its last observation in info["final"]).
    Rewards as NavEnv with reward=None (the default here: no Score calls) or "end" (one Score a finished
    episode)."""

    def __init__(self, sim, n, split="", episodes=None, scorer=None, reward=None, max_steps=80, run=None):
        if reward not in ("end", None):
            raise ValueError("VecNavEnv reward %r: expected 'end' or None (per-step Score calls would serialise the batch)" % (reward,))
        if n < 1:
            raise ValueError("VecNavEnv: n = %d, expected at least 1" % n)
        self.sim, self.n, self.scorer, self.reward_mode, self.max_steps = sim, n, scorer, reward, max_steps
        self.episodes = _Episodes(sim, split, episodes)
        self.run_id = getattr(run, "run_id", run) or ""
        self.sessions, self.current = [None] * n, [None] * n
        self.action_space, self.observation_space = ACTION_SPACE, OBSERVATION_SPACE

    def _start(self, i):
        ep = self.episodes.pick()
        obs = self.sim.start(ep.episode_id, run_id=self.run_id)
        self.sessions[i], self.current[i] = obs.session_id, ep
        return obs

    def reset(self, seed=None, options=None):
        """(observations, infos): one new session per slot."""
        self.close()
        obs = [self._start(i) for i in range(self.n)]
        return obs, [{"episode": e} for e in self.current]

    def step(self, actions):
        """One action per slot (indices into ACTIONS or names): (observations, rewards, terminated,
        truncated, infos). A refused item raises navchat.Error with `item` its slot."""
        if len(actions) != self.n:
            raise ValueError("VecNavEnv.step: %d actions for %d environments" % (len(actions), self.n))
        if self.sessions[0] is None:
            raise ValueError("VecNavEnv.step: call reset() first")
        batch = [(self.sessions[i], _action(a, "VecNavEnv.step[%d]" % i)) for i, a in enumerate(actions)]
        obs = self.sim.act_batch(batch)
        rewards, term, trunc, infos = [0.0] * self.n, [False] * self.n, [False] * self.n, [{} for _ in range(self.n)]
        ended = []
        for i, o in enumerate(obs):
            if o.stopped:
                term[i] = True
            elif o.steps >= self.max_steps:
                trunc[i] = True
            else:
                continue
            ended.append(i)
        for i in ended:
            if self.reward_mode == "end" and self.scorer is not None and (term[i] or not self.run_id):
                try:
                    s = self.scorer.score(self.sessions[i])
                    rewards[i] = s.goal_progress
                    infos[i]["score"] = s
                except Error as e:
                    infos[i]["reward"] = "unavailable: %s" % e.details
            infos[i]["final"], infos[i]["episode"] = obs[i], self.current[i]
        if ended:
            self.sim.close([self.sessions[i] for i in ended])
            for i in ended:
                obs[i] = self._start(i)
        return obs, rewards, term, trunc, infos

    def close(self):
        live = [s for s in self.sessions if s]
        if live:
            try:
                self.sim.close(live)
            except Error:
                pass
        self.sessions = [None] * self.n
