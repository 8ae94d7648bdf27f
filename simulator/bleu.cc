#include "simulator/bleu.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "absl/strings/ascii.h"

namespace navchat::sim {
namespace {

bool IsWordChar(unsigned char c) { return absl::ascii_isalnum(c) || c == '_'; }
// Python's string.punctuation.
bool IsPunct(unsigned char c) { return c < 128 && absl::ascii_ispunct(c); }
// str.strip(): ASCII whitespace.
absl::string_view Strip(absl::string_view s) {
  while (!s.empty() && absl::ascii_isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && absl::ascii_isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

using Ngrams = std::map<std::vector<absl::string_view>, int>;

Ngrams CountNgrams(const std::vector<std::string>& tokens, int max_order) {
  Ngrams counts;
  for (int order = 1; order <= max_order; ++order) {
    for (size_t i = 0; i + order <= tokens.size(); ++i) {
      std::vector<absl::string_view> gram(tokens.begin() + i, tokens.begin() + i + order);
      ++counts[std::move(gram)];
    }
  }
  return counts;
}

}  // namespace

std::vector<std::string> SplitSentence(absl::string_view sentence) {
  sentence = Strip(sentence);
  std::vector<std::string> out;
  size_t i = 0;
  while (i < sentence.size()) {
    const bool word = IsWordChar(static_cast<unsigned char>(sentence[i]));
    size_t j = i;
    while (j < sentence.size() && IsWordChar(static_cast<unsigned char>(sentence[j])) == word) ++j;
    std::string piece = absl::AsciiStrToLower(Strip(sentence.substr(i, j - i)));
    i = j;
    if (piece.empty()) continue;
    const bool all_punct = std::all_of(piece.begin(), piece.end(), [](char c) { return IsPunct(c); });
    const bool all_dots = std::all_of(piece.begin(), piece.end(), [](char c) { return c == '.'; });
    if (all_punct && !all_dots) {
      for (char c : piece) out.emplace_back(1, c);
    } else {
      out.push_back(std::move(piece));
    }
  }
  return out;
}

BleuResult CorpusBleu(std::span<const std::vector<std::string>> hypotheses,
                      std::span<const std::vector<std::vector<std::string>>> references, int max_order, bool smooth) {
  BleuResult r;
  std::vector<long> matches(max_order, 0), possible(max_order, 0);
  const size_t n = std::min(hypotheses.size(), references.size());
  for (size_t i = 0; i < n; ++i) {
    const auto& hyp = hypotheses[i];
    const auto& refs = references[i];
    size_t shortest = 0;
    Ngrams merged;
    for (size_t k = 0; k < refs.size(); ++k) {
      shortest = k == 0 ? refs[k].size() : std::min(shortest, refs[k].size());
      for (auto& [gram, count] : CountNgrams(refs[k], max_order)) {
        int& m = merged[gram];
        m = std::max(m, count);
      }
    }
    r.reference_length += static_cast<long>(shortest);
    r.hypothesis_length += static_cast<long>(hyp.size());
    for (const auto& [gram, count] : CountNgrams(hyp, max_order)) {
      auto it = merged.find(gram);
      if (it != merged.end()) matches[gram.size() - 1] += std::min(count, it->second);
    }
    for (int order = 1; order <= max_order; ++order) {
      const long p = static_cast<long>(hyp.size()) - order + 1;
      if (p > 0) possible[order - 1] += p;
    }
  }
  r.precisions.assign(max_order, 0.0);
  for (int k = 0; k < max_order; ++k) {
    if (smooth) {
      r.precisions[k] = (matches[k] + 1.0) / (possible[k] + 1.0);
    } else if (possible[k] > 0) {
      r.precisions[k] = static_cast<double>(matches[k]) / possible[k];
    }
  }
  double geo_mean = 0;
  if (*std::min_element(r.precisions.begin(), r.precisions.end()) > 0) {
    double log_sum = 0;
    for (double p : r.precisions) log_sum += std::log(p) / max_order;
    geo_mean = std::exp(log_sum);
  }
  r.ratio = r.reference_length > 0 ? static_cast<double>(r.hypothesis_length) / r.reference_length : 0.0;
  if (r.ratio > 1.0) {
    r.brevity_penalty = 1.0;
  } else if (r.ratio > 0.0) {
    r.brevity_penalty = std::exp(1.0 - 1.0 / r.ratio);
  } else {
    r.brevity_penalty = 0.0;
  }
  r.bleu = geo_mean * r.brevity_penalty;
  return r;
}

}  // namespace navchat::sim
