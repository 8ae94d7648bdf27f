// The CVDN vocabulary and encodings (reference brief §1.4): specials <PAD> <UNK> <EOS> <NAV> <ORA>
// <TAR>, the target names, the dialogue words seen at least `min_count` times (most frequent first),
// and <BOS> last; navigator histories of 160 ids, each sentence its separator then its words reversed,
// one <EOS>, cut from the left when too long, right-padded with <PAD>.
#ifndef NAVCHAT_AGENTS_TOKENIZER_H_
#define NAVCHAT_AGENTS_TOKENIZER_H_

#include <span>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace navchat::agents {

inline constexpr int kPad = 0, kUnk = 1, kEos = 2, kNav = 3, kOra = 4, kTar = 5;
inline constexpr int kHistoryLength = 160;

// What the navigator's history holds (paper §4.1).
enum class History { kTarget, kLastQa, kAllQa };  // t_O, QA_{i-1}, QA_{1:i-1}
absl::StatusOr<History> ParseHistory(absl::string_view name);  // "target", "last-qa", "all"
absl::string_view HistoryName(History h);

struct Turn {
  bool navigator;  // false: guide (<ORA>)
  std::string text;
};

class Vocab {
 public:
  // From dialogue messages and target names.
  static Vocab Build(std::span<const std::string> messages, std::span<const std::string> targets, int min_count = 5);
  // One token per line; index = line number. Errors name the file and line.
  static absl::StatusOr<Vocab> Load(const std::string& path);
  absl::Status Save(const std::string& path) const;  // atomic

  int size() const { return static_cast<int>(tokens_.size()); }
  int bos() const { return bos_; }
  int Id(absl::string_view token) const;  // kUnk when unknown
  const std::string& Token(int id) const { return tokens_[id]; }
  const std::vector<std::string>& tokens() const { return tokens_; }

  // CVDN tokens of a sentence, as ids.
  std::vector<int> Words(absl::string_view sentence) const;
  // The navigator's input: `turns` (the condition picks which) then <TAR> target, as above.
  std::vector<int> EncodeHistory(std::span<const Turn> turns, absl::string_view target, History history) const;
  // Inverse of one history: stop at <PAD>, each sentence's words back in order.
  std::string DecodeHistory(std::span<const int> ids) const;
  // Speaker output (natural order): drop a leading <BOS>, stop at <EOS>; tokens joined by spaces.
  std::string DecodeWords(std::span<const int> ids) const;

 private:
  explicit Vocab(std::vector<std::string> tokens);
  std::vector<std::string> tokens_;
  absl::flat_hash_map<std::string, int> index_;
  int bos_ = -1;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_TOKENIZER_H_
