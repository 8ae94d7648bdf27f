#include "simulator/bleu.h"

#include <cmath>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace navchat::sim {
namespace {

using ::testing::ElementsAre;

TEST(SplitSentenceTest, CvdnTokenisation) {
  EXPECT_THAT(SplitSentence("Go left, then upstairs!"), ElementsAre("go", "left", ",", "then", "upstairs", "!"));
  EXPECT_THAT(SplitSentence("  I'm lost?! "), ElementsAre("i", "'", "m", "lost", "?", "!"));
  EXPECT_THAT(SplitSentence("wait... ok"), ElementsAre("wait", "...", "ok"));
  // A separator run with a space inside and punctuation stays whole, as in the reference vocabulary.
  EXPECT_THAT(SplitSentence("room, (the big one)"), ElementsAre("room", ", (", "the", "big", "one", ")"));
  EXPECT_THAT(SplitSentence("go_to room2"), ElementsAre("go_to", "room2"));
  // Non-ASCII bytes separate words (Python 2's ASCII \W) and are kept as pieces.
  EXPECT_THAT(SplitSentence("caf\xc3\xa9 door"), ElementsAre("caf", "\xc3\xa9", "door"));
  EXPECT_TRUE(SplitSentence("   ").empty());
}

TEST(CorpusBleuTest, IdenticalIsNearOneAndSmoothingCountsUnigrams) {
  std::vector<std::vector<std::string>> hyp = {{"go", "up", "the", "stairs"}};
  std::vector<std::vector<std::vector<std::string>>> refs = {{{"go", "up", "the", "stairs"}}};
  BleuResult r = CorpusBleu(hyp, refs);
  // Smoothed precisions: 5/5, 4/4, 3/3, 2/2.
  EXPECT_DOUBLE_EQ(r.bleu, 1.0);
  hyp = {{"go", "down", "the", "stairs"}};
  r = CorpusBleu(hyp, refs);
  // matches 3/4, 1/3, 0/2, 0/1 -> smoothed 4/5, 2/4, 1/3, 1/2.
  EXPECT_NEAR(r.bleu, std::pow(4.0 / 5 * 2.0 / 4 * 1.0 / 3 * 1.0 / 2, 0.25), 1e-12);
  EXPECT_THAT(r.precisions, ElementsAre(0.8, 0.5, 1.0 / 3, 0.5));
}

TEST(CorpusBleuTest, BrevityPenaltyAndClipping) {
  std::vector<std::vector<std::string>> hyp = {{"the", "the", "the"}};
  std::vector<std::vector<std::vector<std::string>>> refs = {{{"the", "cat", "is", "on", "the", "mat"}}};
  BleuResult r = CorpusBleu(hyp, refs, 4, /*smooth=*/false);
  EXPECT_DOUBLE_EQ(r.precisions[0], 2.0 / 3);  // "the" clipped to its 2 reference occurrences
  EXPECT_DOUBLE_EQ(r.bleu, 0.0);               // no bigram matches without smoothing
  EXPECT_DOUBLE_EQ(r.ratio, 0.5);
  EXPECT_DOUBLE_EQ(r.brevity_penalty, std::exp(1.0 - 2.0));
}

}  // namespace
}  // namespace navchat::sim
