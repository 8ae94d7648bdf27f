#include "agents/tokenizer.h"

#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace navchat::agents {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

Vocab Small() {
  const std::vector<std::string> messages = {"Go left, then up the stairs!", "go left?!", "Don't go... left",
                                             "go  left", "go left", "go to the bedroom", "go go"};
  const std::vector<std::string> targets = {"towel", "chestofdrawer"};
  return Vocab::Build(messages, targets, /*min_count=*/2);
}

TEST(VocabTest, SpecialsThenTargetsThenWordsByCountThenBos) {
  const Vocab v = Small();
  EXPECT_THAT(std::vector<std::string>(v.tokens().begin(), v.tokens().begin() + 8),
              ElementsAre("<PAD>", "<UNK>", "<EOS>", "<NAV>", "<ORA>", "<TAR>", "chestofdrawer", "towel"));
  EXPECT_EQ(v.Token(8), "go");    // 8 times
  EXPECT_EQ(v.Token(9), "left");  // 5
  EXPECT_EQ(v.tokens().back(), "<BOS>");
  EXPECT_EQ(v.bos(), v.size() - 1);
  EXPECT_EQ(v.Id("stairs"), kUnk);  // once: below min_count
}

TEST(VocabTest, TrickyStringsTokeniseAsCvdnDoes) {
  const Vocab v = Small();
  // Punctuation runs split into characters except runs of dots; contractions split at the apostrophe;
  // non-ASCII letters separate words (Python 2's ASCII \W); everything lower-cased.
  EXPECT_EQ(v.Words("GO LEFT?!").size(), 4u);
  EXPECT_THAT(v.Words("go left?!"), ElementsAre(v.Id("go"), v.Id("left"), v.Id("?"), v.Id("!")));
  EXPECT_THAT(v.Words("don't"), ElementsAre(kUnk, kUnk, kUnk));  // don ' t
  EXPECT_THAT(v.Words("go..."), ElementsAre(v.Id("go"), kUnk));  // "..." is one token
  EXPECT_EQ(v.Words("gö left").size(), 3u);                     // g, ö splits, left
  EXPECT_TRUE(v.Words("   ").empty());
}

TEST(VocabTest, HistoriesReverseEachSentenceAndCutFromTheLeft) {
  const Vocab v = Small();
  const std::vector<Turn> turns = {{true, "go left"}, {false, "go go"}, {true, "left"}, {false, "go"}};
  const std::vector<int> target = v.EncodeHistory(turns, "towel", History::kTarget);
  ASSERT_EQ(target.size(), static_cast<size_t>(kHistoryLength));
  EXPECT_THAT(std::vector<int>(target.begin(), target.begin() + 4), ElementsAre(kTar, v.Id("towel"), kEos, kPad));
  const std::vector<int> last = v.EncodeHistory(turns, "towel", History::kLastQa);
  EXPECT_THAT(std::vector<int>(last.begin(), last.begin() + 7),
              ElementsAre(kNav, v.Id("left"), kOra, v.Id("go"), kTar, v.Id("towel"), kEos));
  const std::vector<int> all = v.EncodeHistory(turns, "towel", History::kAllQa);
  EXPECT_THAT(std::vector<int>(all.begin(), all.begin() + 6),
              ElementsAre(kNav, v.Id("left"), v.Id("go"), kOra, v.Id("go"), v.Id("go")));  // reversed words
  EXPECT_EQ(v.DecodeHistory(all), "<NAV> go left <ORA> go go <NAV> left <ORA> go <TAR> towel");
  // Too long: the oldest ids go, the target and <EOS> stay.
  std::vector<Turn> many(100, Turn{true, "go left"});
  const std::vector<int> cut = v.EncodeHistory(many, "towel", History::kAllQa);
  ASSERT_EQ(cut.size(), static_cast<size_t>(kHistoryLength));
  EXPECT_EQ(cut.back(), kEos);
  EXPECT_EQ(cut[kHistoryLength - 3], kTar);
  EXPECT_NE(cut[0], kPad);
}

TEST(VocabTest, SavesAndLoadsAndNamesBadFiles) {
  const Vocab v = Small();
  const std::string dir = std::filesystem::temp_directory_path() / absl::StrCat("navchat-vocab-", ::getpid());
  std::filesystem::create_directories(dir);
  ASSERT_TRUE(v.Save(dir + "/vocab.txt").ok());
  auto loaded = Vocab::Load(dir + "/vocab.txt");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->tokens(), v.tokens());
  std::ofstream(dir + "/bad.txt") << "<PAD>\n<UNK>\nhello\n";
  auto bad = Vocab::Load(dir + "/bad.txt");
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.status().message(), HasSubstr("bad.txt:3: expected <EOS>"));
  EXPECT_EQ(Vocab::Load(dir + "/missing.txt").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(v.DecodeWords(std::vector<int>{v.bos(), v.Id("go"), v.Id("left"), kEos, v.Id("go")}), "go left");
  EXPECT_EQ(ParseHistory("last-qa").value(), History::kLastQa);
  EXPECT_FALSE(ParseHistory("everything").ok());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace navchat::agents
