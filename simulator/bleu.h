// CVDN tokenisation and corpus BLEU as the reference evaluation computes them.
#ifndef NAVCHAT_SIMULATOR_BLEU_H_
#define NAVCHAT_SIMULATOR_BLEU_H_

#include <span>
#include <string>
#include "absl/strings/string_view.h"
#include <vector>

namespace navchat::sim {

// CVDN's Tokenizer.split_sentence: split on runs of ASCII non-word characters (Python 2's `\W`,
// so non-ASCII bytes separate words), keep the non-blank pieces, lowercase (ASCII), and break a
// piece made only of punctuation into single characters unless it is all dots ("?!" -> "?", "!";
// "..." stays).
std::vector<std::string> SplitSentence(absl::string_view sentence);

struct BleuResult {
  double bleu = 0;
  double brevity_penalty = 0;
  double ratio = 0;  // hypothesis length / reference length
  std::vector<double> precisions;  // per order, smoothed
  long hypothesis_length = 0;
  long reference_length = 0;
};

// Corpus BLEU (Google NMT's compute_bleu): n-gram matches clipped by the maximum count over each
// hypothesis's references, reference length = the shortest reference, brevity penalty exp(1 - 1/ratio)
// when ratio <= 1. With `smooth`, every order's precision is (matches + 1) / (possible + 1), unigrams
// included. `references[i]` are the references of `hypotheses[i]`.
BleuResult CorpusBleu(std::span<const std::vector<std::string>> hypotheses,
                      std::span<const std::vector<std::vector<std::string>>> references, int max_order = 4,
                      bool smooth = true);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_BLEU_H_
