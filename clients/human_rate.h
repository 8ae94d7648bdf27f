// `navchat human rate`: people judge two models' dialogues of the same episode side by side, blind to which
// model made which (the paper's §5 human evaluation), and `--summary` prints the paper's figures.
//
// A study lives in one folder: study.json (the dialogues, the items, each rater's order and token; mode
// 0600) and judgements.jsonl (one line per judgement, appended with one write and fsync). The sources are
// "A" and "B" (two navchat games.jsonl files) and, with --references FILE, "human" (the episode's human
// dialogue from a CVDN or NDH file). An item is one episode and one pair of sources; each rater gets
// `per_rater` items of a deck shuffled once, in an order of their own, each item's two dialogues in a
// random left/right order. The page (same HTTP front as `navchat human web`) shows a rater only the two
// dialogues, the target word and their progress: no source, file or model name, no episode id.
// docs/rating.md has the API and the file formats.
#ifndef NAVCHAT_CLIENTS_HUMAN_RATE_H_
#define NAVCHAT_CLIENTS_HUMAN_RATE_H_

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/statusor.h"

namespace navchat::clients {

// Adds `rate` under `human`; after parsing, `*run` returns its exit code.
void AddRateCommand(CLI::App* human, std::function<int()>* run);

namespace rate {

// Sources by index: kA and kB are --games' two files, kHuman the --references file.
enum Source { kA = 0, kB = 1, kHuman = 2 };
const char* SourceLabel(int source);  // "A", "B", "human"

struct Turn {
  bool navigator = true;  // else the guide
  std::string text;       // cleaned: no control characters, whitespace collapsed, at most kMaxTurnBytes
};
constexpr size_t kMaxTurnBytes = 500;
constexpr size_t kMaxTurns = 120;  // per dialogue; a longer one is cut (and counted)

struct EpisodeDialogue {
  std::string episode_id, scan, target;
  std::vector<Turn> turns;
  int line = 0;  // where it was read (1-based)
  bool cut = false;
};

struct LoadStats {
  int lines = 0, failed = 0, other_history = 0, empty = 0, cut = 0;
};

// The ok games of a navchat games.jsonl ({"history", "episode_id", "ok", "record"}) of one history
// condition: `history` ("all", "last-qa", "target") or empty for the file's only one. InvalidArgument
// naming FILE:LINE for a line that is not such an object, a record that is not a GameRecord, an episode
// twice in one condition, or several conditions with no `history`; NotFound for a file that cannot be
// read; ResourceExhausted past the size bounds (a line over 4 MiB, a file over 1 GiB).
absl::StatusOr<std::map<std::string, EpisodeDialogue>> LoadGames(const std::string& path, const std::string& history,
                                                                 LoadStats* stats);

// The human dialogue of each episode of a CVDN (`idx`: the game's whole dialog_history) or NDH
// (`inst_idx`: the game's turns from this instance on, as far as the file carries them: the longest
// dialog_history of its game_idx less this instance's own) JSON list. InvalidArgument naming FILE and
// element for a malformed element.
absl::StatusOr<std::map<std::string, EpisodeDialogue>> LoadReferences(const std::string& path, LoadStats* stats);

struct StudyOptions {
  std::string games[2];
  std::string references;   // empty: A and B only
  std::string history;      // see LoadGames
  int raters = 2;
  int per_rater = 0;        // items per rater; 0: every item
  int episodes = 0;         // at most this many paired episodes, drawn at random; 0: all
  uint64_t seed = 1;
  bool lowercase = false;   // show every dialogue lower-cased (learned speakers write lower case, people do not)
};

struct StudyEpisode {
  std::string id, target;
  std::vector<Turn> dialogues[3];  // by Source; kHuman empty without references
};

struct Item {
  int episode = 0;   // index into Study::episodes
  int pair[2] = {kA, kB};  // sources, in Source order
};

struct Rater {
  std::string seat;              // "r1", "r2", ...: what judgements.jsonl names
  std::string token;             // the join link's secret
  std::vector<int> items;        // indices into Study::items, in this rater's order
  std::vector<bool> swapped;     // per position: pair[1] shown first
};

struct Study {
  int version = 1;
  StudyOptions options;
  std::string sha256[3];         // of the input files (kHuman: empty without references)
  std::string host_token;
  std::vector<StudyEpisode> episodes;
  std::vector<Item> items;
  std::vector<Rater> raters;
  std::map<std::string, int> skipped;  // why paired episodes were left out: count per reason
  int per_rater = 0;             // resolved
  int cut = 0;                   // dialogues of the study cut at kMaxTurns
};

// Reads the inputs and deals the items. InvalidArgument naming the flag or FILE:LINE; FailedPrecondition
// when no episode is ok in both files.
absl::StatusOr<Study> BuildStudy(const StudyOptions& options);
// Adds raters up to `raters` (their decks continue the dealing); InvalidArgument for fewer than there are.
absl::Status GrowRaters(Study& study, int raters);

std::string StudyToJson(const Study& study);
absl::StatusOr<Study> StudyFromJson(const std::string& text, const std::string& path);

// One line of judgements.jsonl. `grammatical` and `fluent`: a Source, or -1 for "equal".
struct Judgement {
  std::string rater;
  int position = 0;              // 1-based, in the rater's order
  std::string episode;
  int pair[2] = {kA, kB};
  int shown[2] = {kA, kB};       // left (first), right (second)
  int grammatical = -1, fluent = -1;
  std::string time;              // RFC 3339, UTC
  int line = 0;
};
std::string JudgementLine(const Judgement& j);  // no newline

// Reads judgements.jsonl against `study`. A last line without its newline (a write cut short by a kill:
// never acknowledged to the rater) is dropped, and with `repair` cut from the file; `*dropped` gets its
// length. InvalidArgument naming FILE:LINE for a line that is not a judgement of this study, a rater's
// position judged twice, or one out of its order. A missing file is no judgements.
absl::StatusOr<std::vector<Judgement>> LoadJudgements(const std::string& path, const Study& study, bool repair,
                                                      size_t* dropped);

// Appends `line` + "\n" with one write, then fsync; on a short write the file is cut back to its length
// before, so it never holds half a line that a later append would join.
absl::Status AppendLine(const std::string& path, const std::string& line);

// k of n with its 95 % Wilson score interval (z = 1.959964); n = 0 gives p = lo = hi = 0.
struct Proportion {
  int k = 0, n = 0;
  double p = 0, lo = 0, hi = 0;
};
Proportion Wilson(int k, int n);

// The paper's figures per pair of sources and question: "X is equally or more Q than Y".
struct PairSummary {
  int x = kA, y = kB;
  std::string question;          // "grammatical" or "fluent"
  int n = 0, x_better = 0, y_better = 0, equal = 0;
  Proportion x_at_least_y, y_at_least_x;
};
std::vector<PairSummary> Summarize(const Study& study, const std::vector<Judgement>& judgements);

}  // namespace rate
}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_HUMAN_RATE_H_
