#include "agents/tokenizer.h"

#include <algorithm>
#include <fstream>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "simulator/bleu.h"
#include "simulator/metrics.h"

namespace navchat::agents {

constexpr const char* kSpecials[] = {"<PAD>", "<UNK>", "<EOS>", "<NAV>", "<ORA>", "<TAR>"};

absl::StatusOr<History> ParseHistory(absl::string_view name) {
  if (name == "target") return History::kTarget;
  if (name == "last-qa") return History::kLastQa;
  if (name == "all") return History::kAllQa;
  return absl::InvalidArgumentError(absl::StrCat("history '", name, "': expected target, last-qa or all"));
}

absl::string_view HistoryName(History h) {
  switch (h) {
    case History::kTarget: return "target";
    case History::kLastQa: return "last-qa";
    case History::kAllQa: return "all";
  }
  return "?";
}

Vocab::Vocab(std::vector<std::string> tokens) : tokens_(std::move(tokens)) {
  for (size_t k = 0; k < tokens_.size(); ++k) index_.emplace(tokens_[k], static_cast<int>(k));
  auto it = index_.find("<BOS>");
  bos_ = it == index_.end() ? -1 : it->second;
}

Vocab Vocab::Build(std::span<const std::string> messages, std::span<const std::string> targets, int min_count) {
  std::vector<std::string> tokens(std::begin(kSpecials), std::end(kSpecials));
  absl::flat_hash_map<std::string, int> seen;
  for (const std::string& s : tokens) seen[s] = -1;
  std::vector<std::string> sorted_targets(targets.begin(), targets.end());
  std::sort(sorted_targets.begin(), sorted_targets.end());
  for (const std::string& t : sorted_targets) {
    if (seen.emplace(t, -1).second) tokens.push_back(t);
  }
  // Counts, remembering first appearance: most_common order breaks ties by it.
  std::vector<std::pair<std::string, int>> counts;
  absl::flat_hash_map<std::string, int> where;
  for (const std::string& m : messages) {
    for (const std::string& w : sim::SplitSentence(m)) {
      auto [it, fresh] = where.emplace(w, static_cast<int>(counts.size()));
      if (fresh) counts.emplace_back(w, 0);
      ++counts[it->second].second;
    }
  }
  std::stable_sort(counts.begin(), counts.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
  for (const auto& [w, n] : counts) {
    if (n >= min_count && !seen.contains(w)) tokens.push_back(w);
  }
  tokens.push_back("<BOS>");
  return Vocab(std::move(tokens));
}

absl::StatusOr<Vocab> Vocab::Load(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open vocabulary"));
  std::vector<std::string> tokens;
  std::string line;
  absl::flat_hash_map<std::string, int> seen;
  while (std::getline(in, line)) {
    if (!seen.emplace(line, static_cast<int>(tokens.size())).second) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", tokens.size() + 1, ": token '", line,
                                                     "' already at line ", seen[line] + 1));
    }
    tokens.push_back(line);
  }
  for (int k = 0; k < 6; ++k) {
    if (static_cast<int>(tokens.size()) <= k || tokens[k] != kSpecials[k]) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", k + 1, ": expected ", kSpecials[k]));
    }
  }
  Vocab v(std::move(tokens));
  if (v.bos_ < 0) return absl::InvalidArgumentError(absl::StrCat(path, ": no <BOS> token"));
  return v;
}

absl::Status Vocab::Save(const std::string& path) const {
  return sim::WriteFileAtomically(path, absl::StrCat(absl::StrJoin(tokens_, "\n"), "\n"));
}

int Vocab::Id(absl::string_view token) const {
  auto it = index_.find(token);
  return it == index_.end() ? kUnk : it->second;
}

std::vector<int> Vocab::Words(absl::string_view sentence) const {
  std::vector<int> ids;
  for (const std::string& w : sim::SplitSentence(sentence)) ids.push_back(Id(w));
  return ids;
}

std::vector<int> Vocab::EncodeHistory(std::span<const Turn> turns, absl::string_view target, History history) const {
  std::vector<int> ids;
  auto add = [&](int sep, absl::string_view text) {
    ids.push_back(sep);
    std::vector<int> words = Words(text);
    ids.insert(ids.end(), words.rbegin(), words.rend());
  };
  size_t first = 0;
  if (history == History::kTarget) first = turns.size();
  if (history == History::kLastQa) first = turns.size() >= 2 ? turns.size() - 2 : 0;
  for (size_t k = first; k < turns.size(); ++k) add(turns[k].navigator ? kNav : kOra, turns[k].text);
  add(kTar, target);
  ids.push_back(kEos);
  if (static_cast<int>(ids.size()) > kHistoryLength) ids.erase(ids.begin(), ids.end() - kHistoryLength);
  ids.resize(kHistoryLength, kPad);
  return ids;
}

std::string Vocab::DecodeHistory(std::span<const int> ids) const {
  std::vector<std::string> sentences;
  std::vector<std::string> words;
  auto flush = [&] {
    if (words.empty()) return;
    std::reverse(words.begin(), words.end());
    sentences.push_back(absl::StrJoin(words, " "));
    words.clear();
  };
  for (int id : ids) {
    if (id == kPad) break;
    if (id == kNav || id == kOra || id == kTar || id == kEos) {
      flush();
      if (id != kEos) sentences.push_back(tokens_[id]);
      continue;
    }
    words.push_back(tokens_[id]);
  }
  flush();
  return absl::StrJoin(sentences, " ");
}

std::string Vocab::DecodeWords(std::span<const int> ids) const {
  std::vector<std::string> words;
  for (size_t k = 0; k < ids.size(); ++k) {
    if (k == 0 && ids[k] == bos_) continue;
    if (ids[k] == kEos || ids[k] == kPad) break;
    words.push_back(tokens_[ids[k]]);
  }
  return absl::StrJoin(words, " ");
}

}  // namespace navchat::agents
