#include "simulator/language.h"

#include "absl/strings/str_cat.h"

namespace navchat::sim {

namespace {

Direction Side(const std::string& w) {
  if (w == "left") return Direction::kLeft;
  if (w == "right") return Direction::kRight;
  return Direction::kNone;
}

}  // namespace

Direction FirstDirection(std::span<const std::string> words) {
  for (size_t i = 0; i < words.size(); ++i) {
    const std::string& w = words[i];
    if (Direction d = Side(w); d != Direction::kNone) return d;
    if (w == "straight" || w == "forward" || w == "ahead") return Direction::kAhead;
    if (w == "around" || w == "back" || w == "behind") {
      for (size_t j = i + 1; j < std::min(words.size(), i + 3); ++j) {
        if (Direction d = Side(words[j]); d != Direction::kNone) return d;
      }
      return Direction::kBack;
    }
  }
  return Direction::kNone;
}

const char* DirectionName(Direction d) {
  switch (d) {
    case Direction::kAhead: return "ahead";
    case Direction::kBack: return "back";
    case Direction::kLeft: return "left";
    case Direction::kRight: return "right";
    default: return "none";
  }
}

std::string FirstRoom(std::span<const std::string> words, const absl::flat_hash_set<std::string>& rooms) {
  for (size_t i = 0; i < words.size(); ++i) {
    if (i + 1 < words.size()) {
      std::string two = absl::StrCat(words[i], " ", words[i + 1]);
      if (rooms.contains(two)) return two;
    }
    if (rooms.contains(words[i])) return words[i];
  }
  return "";
}

LanguageScores ScoreLanguage(std::span<const std::vector<std::string>> hypotheses,
                             std::span<const std::vector<std::string>> references,
                             const absl::flat_hash_set<std::string>& rooms) {
  LanguageScores s;
  s.count = static_cast<int>(std::min(hypotheses.size(), references.size()));
  if (s.count == 0) return s;
  int exact = 0, direction_right = 0, room_right = 0;
  long unigrams = 0, bigrams = 0;
  absl::flat_hash_set<std::string> sentences, words, pairs;
  for (int i = 0; i < s.count; ++i) {
    const std::vector<std::string>& h = hypotheses[i];
    const std::vector<std::string>& r = references[i];
    exact += h == r ? 1 : 0;
    if (Direction want = FirstDirection(r); want != Direction::kNone) {
      ++s.direction_count;
      direction_right += FirstDirection(h) == want ? 1 : 0;
    }
    if (std::string want = FirstRoom(r, rooms); !want.empty()) {
      ++s.room_count;
      room_right += FirstRoom(h, rooms) == want ? 1 : 0;
    }
    std::string joined;
    for (size_t k = 0; k < h.size(); ++k) {
      absl::StrAppend(&joined, k ? " " : "", h[k]);
      words.insert(h[k]);
      if (k + 1 < h.size()) pairs.insert(absl::StrCat(h[k], " ", h[k + 1]));
    }
    sentences.insert(joined);
    unigrams += static_cast<long>(h.size());
    bigrams += h.size() > 1 ? static_cast<long>(h.size()) - 1 : 0;
  }
  s.exact_match = static_cast<double>(exact) / s.count;
  s.direction_accuracy = s.direction_count ? static_cast<double>(direction_right) / s.direction_count : 0;
  s.room_accuracy = s.room_count ? static_cast<double>(room_right) / s.room_count : 0;
  s.distinct = static_cast<int>(sentences.size());
  s.vocabulary = static_cast<int>(words.size());
  s.distinct_1 = unigrams ? static_cast<double>(words.size()) / unigrams : 0;
  s.distinct_2 = bigrams ? static_cast<double>(pairs.size()) / bigrams : 0;
  return s;
}

}  // namespace navchat::sim
