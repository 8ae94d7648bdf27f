"""The coordinator (navchat-coordinator) from Python: episodes, evaluation runs and games, and the game
options as `navchat eval` spells them."""
from navchat import _channel
from navchat.v1 import agents_pb2 as apb
from navchat.v1 import agents_pb2_grpc as apb_grpc
from navchat.v1 import simulator_pb2 as pb

__all__ = ["Coordinator", "game_options", "normalize_options", "HISTORIES", "history_of", "history_name",
           "RULES", "HORIZONS"]

HISTORIES = {"target": apb.HISTORY_TARGET, "last-qa": apb.HISTORY_LAST_QA, "all": apb.HISTORY_ALL}
RULES = {"confidence": apb.BRANCH_RULE_CONFIDENCE, "mean-confidence": apb.BRANCH_RULE_MEAN_CONFIDENCE,
         "horizon-confidence": apb.BRANCH_RULE_HORIZON_CONFIDENCE, "progress": apb.BRANCH_RULE_PROGRESS}
HORIZONS = {"fixed": apb.HORIZON_UNSPECIFIED, "next-question": apb.HORIZON_NEXT_QUESTION, "end": apb.HORIZON_END}


def history_of(name):
    if name not in HISTORIES:
        raise ValueError("history %r: expected target, last-qa or all" % (name,))
    return HISTORIES[name]


def history_name(h):
    return {v: k for k, v in HISTORIES.items()}.get(h, "model")


def rule_name(r):
    return {v: k for k, v in RULES.items()}.get(r, "confidence" if r == 0 else "rule-%d" % r)


def horizon_name(h):
    return {v: k for k, v in HORIZONS.items()}.get(h, "fixed")


def normalize_options(o):
    """GameOptions with every default filled in, as the engine does (engine/options.cc); ValueError
    naming the option out of range."""
    o2 = apb.GameOptions()
    o2.CopyFrom(o)
    o = o2
    o.branches = o.branches or 1
    o.ask_every = o.ask_every or 4
    o.max_exchanges = o.max_exchanges or 20
    o.max_actions = o.max_actions or 80
    o.horizon_actions = o.horizon_actions or 5
    o.temperature = o.temperature or 0.6
    o.rollouts = o.rollouts or o.branches
    o.rule = o.rule or apb.BRANCH_RULE_CONFIDENCE
    for field, lo, hi in (("branches", 1, 4), ("rollouts", 1, 4), ("ask_every", 1, 80), ("max_exchanges", 0, 40),
                          ("max_actions", 1, 80), ("horizon_actions", 1, 80), ("budget", 0, 1 << 20)):
        v = getattr(o, field)
        if not lo <= v <= hi:
            raise ValueError("options.%s: %d, expected %d..%d" % (field, v, lo, hi))
    if o.branches * o.branches * o.rollouts > 64:
        raise ValueError("options: branches^2 * rollouts = %d, at most 64" % (o.branches * o.branches * o.rollouts))
    if not 0 <= o.temperature <= 10:
        raise ValueError("options.temperature: %g, expected 0..10" % o.temperature)
    return o


def game_options(branches=1, rollouts=0, rule="confidence", horizon="fixed", horizon_actions=5, temperature=0.6,
                 budget=0, seed=1, history=None, ask_every=0, max_exchanges=0, max_actions=0, run_id=""):
    """GameOptions from `navchat eval`'s flags and defaults (--branches 1 --rule confidence --horizon fixed
    --horizon-actions 5 --temperature 0.6 --seed 1), normalized. ValueError naming a bad name or range."""
    if rule not in RULES:
        raise ValueError("rule %r: expected confidence, horizon-confidence, mean-confidence or progress" % (rule,))
    if horizon not in HORIZONS:
        raise ValueError("horizon %r: expected fixed, next-question or end" % (horizon,))
    o = apb.GameOptions(branches=branches, rollouts=rollouts, rule=RULES[rule], horizon=HORIZONS[horizon],
                        horizon_actions=horizon_actions, temperature=temperature, budget=budget, seed=seed,
                        ask_every=ask_every, max_exchanges=max_exchanges, max_actions=max_actions, run_id=run_id)
    if history is not None:
        o.history = history_of(history) if isinstance(history, str) else history
    return normalize_options(o)


class Coordinator:
    """A client of navchat-coordinator under one credential (an evaluator's gets scores). Methods raise
    navchat.Error ("Coordinator.<Rpc>", code, field) when refused."""

    def __init__(self, address=None, token=None, token_file=None, *, role="evaluator", channel=None,
                 game_timeout=1800.0, timeout=30.0, tls_ca=None, tls_cert=None, tls_key=None):
        self.token = _channel.read_token(token, token_file, role)
        self.channel = channel or _channel.make_channel(address, tls_ca, tls_cert, tls_key)
        self.stub = apb_grpc.CoordinatorStub(self.channel)
        self.md = _channel.metadata(self.token)
        self.timeout, self.game_timeout = timeout, game_timeout

    def _call(self, name, request, timeout=None):
        return _channel.call("Coordinator." + name, getattr(self.stub, name), request, self.md, timeout or self.timeout)

    def describe(self):
        return self._call("Describe", apb.DescribeRequest())

    def list_episodes(self, split=""):
        return _channel.all_pages(
            lambda token: self._call("ListEpisodes", pb.ListEpisodesRequest(split=split, page_token=token)), "episodes")

    def create_run(self, split, max_actions=0):
        """An evaluation run of `split` under this (evaluator's) credential: the Run."""
        return self._call("CreateRun", pb.CreateRunRequest(split=split, max_actions=max_actions))

    def play_game(self, episode_id, options=None, **kw):
        """One game of `episode_id`: the GameRecord (with a score for an evaluator; on a hidden split only
        when options.run_id names this evaluator's run). `options` is GameOptions, or give game_options()'s
        keywords."""
        if options is None:
            options = game_options(**kw)
        elif kw:
            raise ValueError("Coordinator.play_game: give options or keywords, not both")
        return self._call("PlayGame", apb.PlayGameRequest(episode_id=episode_id, options=options), self.game_timeout)

    def close(self):
        self.channel.close()
