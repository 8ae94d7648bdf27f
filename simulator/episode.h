// Episodes: CVDN games and NDH instances. What a navigator may see (EpisodeView) and the ground
// truth (EpisodeGoal) are separate types: code that serves navigators takes an EpisodeView and so
// cannot reach end viewpoints, planner or human paths.
#ifndef NAVCHAT_SIMULATOR_EPISODE_H_
#define NAVCHAT_SIMULATOR_EPISODE_H_

#include <optional>
#include <string>
#include "absl/strings/string_view.h"
#include <vector>

#include "absl/status/statusor.h"
#include "simulator/world.h"

namespace navchat::sim {

enum class EpisodeKind { kCvdnGame, kNdh, kGameSetup };
enum class Speaker { kNavigator, kGuide };

struct DialogTurn {
  Speaker speaker = Speaker::kNavigator;
  int nav_idx = 0;  // index into the visited viewpoints when the message was sent
  std::string message;
};

// The public part of an episode.
struct EpisodeView {
  std::string id;  // inst_idx (NDH) or idx (CVDN), as a string
  EpisodeKind kind = EpisodeKind::kNdh;
  std::string scan;
  std::string target;   // "plant"
  int start_viewpoint = -1;  // index into the scan's Scene
  double start_heading = 0.0;  // radians
  int game_idx = -1;
  std::vector<DialogTurn> history;  // dialogue before the start (NDH); empty for a game from its start
  std::vector<int> nav_history;     // viewpoints visited before the start (NDH)
};

// The ground truth, which only the server and evaluators hold.
struct EpisodeGoal {
  std::vector<int> end_viewpoints;  // the goal room's viewpoints, CVDN's end_panos order
  std::vector<int> planner_path;    // the guide's shortest-path view at the start (may be empty)
  std::vector<int> player_path;     // the human navigator's path from the start (may be empty)
  std::vector<DialogTurn> reference_dialog;  // a CVDN game's human dialogue (BLEU references)
  std::string end_region;
  // Metrics the file itself carries (NDH), kept to check against.
  std::optional<double> r2r_success, r2r_oracle_success, r2r_spl, r2r_oracle_spl;
};

struct Episode {
  EpisodeView view;
  EpisodeGoal goal;
};

// Parses a CVDN (`idx`, `nav_steps`, ...) or NDH (`inst_idx`, `player_path`, ...) JSON list, told
// apart per element. Every viewpoint is checked against `world`. InvalidArgument naming the file,
// element and field on bad data; NotFound for a missing file or unknown scan.
absl::StatusOr<std::vector<Episode>> LoadEpisodes(const std::string& path, const World& world);
absl::StatusOr<std::vector<Episode>> ParseEpisodes(absl::string_view json_text, absl::string_view source,
                                                   const World& world);

// One episode per game set-up of house_target_tuple.json (no dialogue, start heading pi, the CVDN web
// client's initial camera). Ids are "<scan>_<row>".
std::vector<Episode> GameSetupEpisodes(const World& world);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_EPISODE_H_
