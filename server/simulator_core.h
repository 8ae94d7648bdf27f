// The simulator service's core, free of gRPC: episodes by split, sessions, roles and limits. The
// session table is the one place with a mutex. Thread-safe.
#ifndef NAVCHAT_SERVER_SIMULATOR_CORE_H_
#define NAVCHAT_SERVER_SIMULATOR_CORE_H_

#include <atomic>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "server/auth.h"
#include "simulator/episode.h"
#include "simulator/metrics.h"
#include "simulator/nav_state.h"
#include "simulator/world.h"

namespace navchat::server {

struct RunInfo;

struct CoreOptions {
  int max_sessions = 100000;
  int max_sessions_per_principal = 10000;
  absl::Duration idle_timeout = absl::Minutes(30);
  int max_batch = 4096;     // ActBatch items, Close ids
  int max_fork = 64;        // copies per Fork
  int max_session_actions = 1000;  // actions one session may take (its trajectory and state stay bounded)
  int max_page_size = 1000;
  int max_runs_per_principal = 20;  // evaluation runs an evaluator may create (a leaderboard's limit)
  std::string audit_log;            // JSON lines: every run created and every hidden-split score; empty: none
  // A folder the replicas share (a volume): a claim file per run created and per hidden-split episode
  // scored, made with O_EXCL, so the limits hold across replicas and restarts. Empty: this process's memory.
  std::string score_ledger;
  std::vector<std::string> hidden_splits;  // planner views only for trusted guides; scores only
  std::function<absl::Time()> clock = [] { return absl::Now(); };
  // Every SessionView carries the snapshot its signed state is made from (the gRPC server's; the
  // in-process simulator needs none).
  bool snapshots = false;
  // A run's public id from its info (the server signs it, so replicas sharing the key know every run),
  // and back; unset: "run-<random>", known only here.
  std::function<std::string(const RunInfo&)> sign_run;
  std::function<absl::StatusOr<RunInfo>(const std::string&)> verify_run;
  // The bounds of a session's GuideRules: a game may ask no more often than every guide_min_ask_every
  // actions, answer at most guide_max_exchanges questions and guide_max_answers_per_question reads at
  // one; a session started without rules gets these.
  int guide_min_ask_every = 1;
  int guide_max_exchanges = 40;
  int guide_max_answers_per_question = 4;
};

// The game a session is played in, as the guide is held to it (StartSessionRequest.rules, resolved
// against the server's bounds at Start), and the guide's reads so far. Travels in the signed state.
struct GuideRules {
  int ask_every = 1;             // actions between questions
  int max_exchanges = 40;        // questions answered at most
  int answers_per_question = 4;  // planner views read at one question (RMM's N answers)
};
struct GuideCount {
  int exchanges = 0;         // questions answered
  int answered_at_step = 0;  // the session's steps at the last one
  int answers_at_step = 0;   // planner views read at it
};

struct SplitEpisodes {
  std::string split;
  std::vector<sim::Episode> episodes;
};

// A session as it travels between replicas (ExportSession/ResumeSession, Observation.state): ids,
// never indices, and never the goal.
struct SessionSnapshot {
  std::string id;  // the session's (empty in an exported token of old)
  std::string episode_id;
  std::string scan;
  std::string owner;
  std::string guide;
  std::vector<std::string> trajectory;  // viewpoint ids, the start first
  std::string viewpoint;
  int heading_step = 0;
  int elevation_level = 1;
  int steps = 0;
  bool stopped = false;
  std::string run;    // the evaluation run it belongs to, if any
  bool root = true;   // false for a fork (or a fork's resumption)
  std::string game;   // the game it belongs to (a game token's), if any
  GuideRules rules;
  GuideCount count;
};

// What a handler converts into an Observation.
struct SessionView {
  std::string id;
  sim::NavState state;
  std::optional<SessionSnapshot> snapshot;  // with CoreOptions::snapshots, for a caller that keeps states
};

// An evaluation run (CreateRun): an evaluator's one scoring of a split. On a hidden split a session is
// scored only within a run, from a root session of the run, after it has ended, once per episode.
struct RunInfo {
  std::string id, split, evaluator;
  absl::Time created;
  int max_actions = 80;
  bool hidden = false;
};

// Monotonic counters for /metrics.
struct SessionCounters {
  std::atomic<uint64_t> started{0}, forked{0}, resumed{0}, closed{0}, expired{0}, actions{0};
  std::atomic<uint64_t> adopted{0}, evicted{0};  // states taken from calls; client-held copies dropped at the limit
};

struct PlannerResult {
  std::vector<int> path;
  std::vector<sim::NavState> views;  // at each node, facing the next one
  std::optional<SessionSnapshot> snapshot;  // the session after the read (its question counted), as SessionView's
};

class SimulatorCore {
 public:
  SimulatorCore(std::shared_ptr<const sim::World> world, std::vector<SplitEpisodes> splits, CoreOptions options);

  const sim::World& world() const { return *world_; }
  // The public part of the episodes of `split` (all when empty), from `offset`.
  struct EpisodePage {
    struct Entry {
      const sim::EpisodeView* view;
      const std::string* split;
      const std::string* id;  // the id StartSession takes
    };
    std::vector<Entry> episodes;
    int next_offset = -1;
  };
  absl::StatusOr<EpisodePage> ListEpisodes(const std::string& split, int offset, int page_size) const;

  // Evaluator: a new evaluation run of `split` whose sessions act at most `max_actions` times.
  // ResourceExhausted past max_runs_per_principal.
  absl::StatusOr<RunInfo> CreateRun(const Principal& who, const std::string& split, int max_actions);
  // `run`: empty, or a run of the episode's split the session belongs to. `rules`: the game's, 0 for
  // the server's bound (InvalidArgument outside 0..80, 0..40, 0..4; the stricter of them and the
  // server's bounds hold). `game`: the game the session and its forks belong to (a verified game
  // token's, whose owner is `who`). A game-scoped caller starts none (PermissionDenied).
  absl::StatusOr<SessionView> Start(const Principal& who, const std::string& episode_id, const std::string& guide,
                                    const std::string& run = "", const GuideRules& rules = {0, 0, 0},
                                    const std::string& game = "");
  absl::StatusOr<SessionView> Observe(const Principal& who, const std::string& id);
  absl::StatusOr<SessionView> Act(const Principal& who, const std::string& id, sim::Action action);
  absl::StatusOr<std::vector<SessionView>> Fork(const Principal& who, const std::string& id, int count);
  // `missing_ok` (a client that holds its sessions' states): ids this replica lacks are skipped.
  absl::StatusOr<int> Close(const Principal& who, const std::vector<std::string>& ids, bool missing_ok = false);
  // The guide's read, held to the session's game (GuideRules): not after stop (FailedPrecondition), on a
  // fork only when `asker` is the coordinator's own token of the session's game (PermissionDenied), at
  // a question only: the first, or ask_every actions after the last (FailedPrecondition), at most
  // max_exchanges questions and answers_per_question reads at one (ResourceExhausted). `asker` (the
  // navigator the guide answers; null when the guide did not say) must be able to observe the session.
  // Admins and oracle credentials (the teacher: never a hidden split) read without these rules.
  absl::StatusOr<PlannerResult> Planner(const Principal& who, const std::string& id, int hops,
                                        const Principal* asker = nullptr);
  absl::StatusOr<sim::ItemScore> Score(const Principal& who, const std::string& id);
  // The owner's session as a snapshot; `close` removes it.
  absl::StatusOr<SessionSnapshot> Export(const Principal& who, const std::string& id, bool close);
  // A new session from a snapshot whose owner is `who`; FailedPrecondition when this server lacks its
  // episode or viewpoints.
  absl::StatusOr<SessionView> Resume(const Principal& who, const SessionSnapshot& snapshot);
  // A call's `state` (a verified snapshot with its session id): the session here takes it when missing
  // or in another state, so the call is served as on the replica that made the state. Adopted sessions
  // are client-held: counted in their owner's limit (the owner in the signed state), and dropped, the
  // owner's least recently used first, when that owner's or the server's limit is reached by the same
  // owner (the client's next call brings them back); so are the sessions a caller that keeps states
  // (Principal::keeps_states) starts, forks, resumes or acts on. One credential never evicts another's.
  // The guide's count (GuideCount) of a session held here never goes back: a state with an older count
  // takes the count held here.
  // FailedPrecondition when this server lacks its episode, viewpoints or run.
  absl::Status Adopt(const SessionSnapshot& snapshot);

  // Admin: a new split; AlreadyExists when the name is taken. Returns the number of episodes.
  absl::StatusOr<int> LoadSplit(const Principal& who, const std::string& split, std::vector<sim::Episode> episodes,
                                bool hidden);

  // Drops sessions idle longer than idle_timeout; returns how many.
  int ExpireIdle();
  int num_sessions() const;
  int num_client_held() const;
  const CoreOptions& options() const { return options_; }
  // The gRPC server's, once, before serving: views carry snapshots, and run ids are signed by `sign`
  // and learnt from any replica by `verify` (CoreOptions::snapshots, sign_run, verify_run).
  void EnableStates(std::function<std::string(const RunInfo&)> sign,
                    std::function<absl::StatusOr<RunInfo>(const std::string&)> verify) {
    options_.snapshots = true;
    options_.sign_run = std::move(sign);
    options_.verify_run = std::move(verify);
  }
  const SessionCounters& counters() const { return counters_; }

 private:
  struct EpisodeRef {
    const sim::Episode* episode;
    const std::string* split;
    const std::string* id;  // the id StartSession takes
    bool hidden;
  };
  struct Split {
    std::string name;
    std::vector<sim::Episode> episodes;
    std::vector<std::string> ids;  // the ids StartSession takes, aligned with episodes
    bool hidden = false;
  };
  struct Session {
    EpisodeRef ref;
    sim::NavState state;
    std::vector<int> trajectory;  // viewpoints, one per action, start included
    std::string owner;
    std::string guide;
    absl::Time last_used;
    std::string run;    // its evaluation run, if any
    bool root = true;   // false for forks
    bool client_held = false;  // its client keeps its state (see Adopt): evictable, its owner's first
    std::string game;          // the game it belongs to (Principal::game), if any
    GuideRules rules;
    GuideCount count;
  };
  struct Run {
    RunInfo info;
    absl::flat_hash_set<std::string> scored;  // episode ids
  };
  // Appends to audit_log (one write, fsync); Unavailable when it cannot, and the caller then refuses.
  absl::Status Audit(const std::string& json_line) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Claims `name` in the score ledger (O_EXCL, the line written and synced): AlreadyExists when another
  // replica or an earlier process did, Unavailable when it cannot be written. OK without a ledger.
  absl::Status ClaimLocked(const std::string& name, const std::string& json_line) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  absl::Status CheckRole(const Principal& who, std::initializer_list<Role> roles, absl::string_view what) const;
  // The session if it exists and has not expired. Caller holds mu_.
  absl::StatusOr<Session*> FindLocked(const std::string& id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status CheckOwner(const Principal& who, const Session& s, const std::string& id) const;
  // `id` empty: a new one. Makes room by expiring idle sessions and evicting the owner's own client-held
  // ones (never another credential's).
  absl::StatusOr<std::string> InsertLocked(Session session, std::string id = "") ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Room for `count` more sessions of `owner`, in the server's and in the owner's limit; `keep`: a
  // session not to evict (the one being forked).
  absl::Status MakeRoomLocked(const std::string& owner, int count, const std::string& keep = "")
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Drops at least `need` of `owner`'s client-held sessions (an eighth of them when more), least
  // recently used first, but `keep`; returns how many.
  size_t EvictOwnLocked(const std::string& owner, size_t need, const std::string& keep) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The run `id` names: known here, or (with CoreOptions::verify_run) verified and learnt.
  absl::StatusOr<Run*> FindRunLocked(const std::string& id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // With CoreOptions::snapshots and a caller that keeps states: the view's snapshot too.
  SessionView ViewLocked(const Principal& who, const std::string& id, const Session& s) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void MarkHeldLocked(Session& s) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Counts a guide's read of the session as an answer to its game's question, or says why it is none.
  absl::Status CountAnswerLocked(Session& session, const std::string& id, const Principal* asker)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The session here is in the snapshot's state (same owner, episode, run, position and path).
  static bool SameState(const Session& here, const SessionSnapshot& snap);
  // A snapshot of a run's session fits its run (known or verified here): split and action limit.
  absl::Status CheckRunLocked(const SessionSnapshot& snap, const std::string& split) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  SessionSnapshot SnapshotOf(const std::string& id, const Session& s) const;
  // A session from a snapshot, checked against this server's episodes and viewpoints.
  absl::StatusOr<Session> FromSnapshot(const SessionSnapshot& snap) const;
  void AddSplitLocked(std::string name, std::vector<sim::Episode> episodes, bool hidden)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(data_mu_);
  absl::StatusOr<EpisodeRef> FindEpisode(const std::string& id) const;
  void EraseLocked(const std::string& id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  int ExpireIdleLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  std::string NewId() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  std::shared_ptr<const sim::World> world_;
  CoreOptions options_;
  SessionCounters counters_;

  // Splits only grow (LoadSplit); a deque keeps the episodes sessions point at in place.
  mutable absl::Mutex data_mu_ ABSL_ACQUIRED_BEFORE(mu_);
  std::deque<Split> splits_ ABSL_GUARDED_BY(data_mu_);
  absl::flat_hash_map<std::string, EpisodeRef> episodes_ ABSL_GUARDED_BY(data_mu_);

  mutable absl::Mutex mu_;
  absl::flat_hash_map<std::string, Session> sessions_ ABSL_GUARDED_BY(mu_);
  absl::flat_hash_map<std::string, int> per_owner_ ABSL_GUARDED_BY(mu_);  // sessions by owner, client-held too
  int held_ ABSL_GUARDED_BY(mu_) = 0;                                     // client-held sessions
  absl::flat_hash_map<std::string, Run> runs_ ABSL_GUARDED_BY(mu_);
  absl::flat_hash_map<std::string, int> runs_per_principal_ ABSL_GUARDED_BY(mu_);
};

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_SIMULATOR_CORE_H_
