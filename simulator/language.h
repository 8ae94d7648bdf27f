// What a speaker's utterances say, beside BLEU: whether they match a reference word for word, name the
// reference's first turn direction and next room, and how varied the language is. The measures behind
// `navchat train bleu` (identical-state comparison with the scripted guide) and RMM's language drift.
#ifndef NAVCHAT_SIMULATOR_LANGUAGE_H_
#define NAVCHAT_SIMULATOR_LANGUAGE_H_

#include <span>
#include <string>
#include <vector>

#include "absl/container/flat_hash_set.h"

namespace navchat::sim {

enum class Direction { kNone, kAhead, kBack, kLeft, kRight };

// The first turn direction an utterance names (its tokens, as SplitSentence gives them): "left",
// "right"; "straight"/"forward"/"ahead"; "around"/"back"/"behind". A word that modifies another
// ("behind left" is left, "turn back right" is right) does not stand alone: a back word followed within
// two tokens by a side is that side.
Direction FirstDirection(std::span<const std::string> words);
const char* DirectionName(Direction d);

// The first room an utterance names: the first token (or two-token phrase, "living room") in `rooms`.
std::string FirstRoom(std::span<const std::string> words, const absl::flat_hash_set<std::string>& rooms);

struct LanguageScores {
  int count = 0;
  double exact_match = 0;        // hypotheses equal to their reference, token for token
  int direction_count = 0;       // references that name a direction
  double direction_accuracy = 0; // of those, hypotheses whose first direction is the reference's
  int room_count = 0;            // references that name a room
  double room_accuracy = 0;      // of those, hypotheses whose first room is the reference's
  int distinct = 0;              // distinct hypotheses
  int vocabulary = 0;            // distinct words in the hypotheses
  double distinct_1 = 0, distinct_2 = 0;  // distinct unigrams / bigrams over all of them
};
// `hypotheses[i]` against `references[i]` (tokens); empty spans give zeros.
LanguageScores ScoreLanguage(std::span<const std::vector<std::string>> hypotheses,
                             std::span<const std::vector<std::string>> references,
                             const absl::flat_hash_set<std::string>& rooms);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_LANGUAGE_H_
