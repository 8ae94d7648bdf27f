#include "simulator/language.h"

#include "gtest/gtest.h"
#include "simulator/bleu.h"

namespace navchat::sim {
namespace {

Direction Of(const char* s) { return FirstDirection(SplitSentence(s)); }

TEST(LanguageTest, TheFirstDirectionIsTheScriptedGuidesTurn) {
  // The scripted guide's turn phrases (simulator/scripted.cc) and human ones.
  EXPECT_EQ(Of("Go straight ahead and go through the door."), Direction::kAhead);
  EXPECT_EQ(Of("Keep going straight, then turn right."), Direction::kAhead);
  EXPECT_EQ(Of("Head forward."), Direction::kAhead);
  EXPECT_EQ(Of("Turn around and go down the stairs."), Direction::kBack);
  EXPECT_EQ(Of("Turn back the way you came."), Direction::kBack);
  EXPECT_EQ(Of("Go back behind you."), Direction::kBack);
  EXPECT_EQ(Of("Take a left into the kitchen, then turn right."), Direction::kLeft);
  EXPECT_EQ(Of("go to your right"), Direction::kRight);
  EXPECT_EQ(Of("It is behind left of you"), Direction::kLeft);
  EXPECT_EQ(Of("turn back right"), Direction::kRight);
  EXPECT_EQ(Of("You found it!"), Direction::kNone);
  EXPECT_STREQ(DirectionName(Of("turn around")), "back");
}

TEST(LanguageTest, TheFirstRoomMayBeTwoWords) {
  const absl::flat_hash_set<std::string> rooms = {"kitchen", "living room", "bedroom", "room"};
  EXPECT_EQ(FirstRoom(SplitSentence("Go into the living room, then the kitchen."), rooms), "living room");
  EXPECT_EQ(FirstRoom(SplitSentence("The kitchen is ahead"), rooms), "kitchen");
  EXPECT_EQ(FirstRoom(SplitSentence("Go left"), rooms), "");
}

TEST(LanguageTest, ScoresCountMatchesDirectionsRoomsAndVariety) {
  const absl::flat_hash_set<std::string> rooms = {"kitchen", "bedroom"};
  const std::vector<std::vector<std::string>> refs = {
      SplitSentence("turn left into the kitchen"), SplitSentence("go straight to the bedroom"),
      SplitSentence("you found it"), SplitSentence("turn right")};
  const std::vector<std::vector<std::string>> hyps = {
      SplitSentence("turn left into the kitchen"), SplitSentence("turn left to the kitchen"),
      SplitSentence("turn left into the kitchen"), SplitSentence("go right")};
  const LanguageScores s = ScoreLanguage(hyps, refs, rooms);
  EXPECT_EQ(s.count, 4);
  EXPECT_DOUBLE_EQ(s.exact_match, 0.25);
  EXPECT_EQ(s.direction_count, 3);                  // "you found it" names none
  EXPECT_DOUBLE_EQ(s.direction_accuracy, 2.0 / 3);  // left=left, left!=ahead, right=right
  EXPECT_EQ(s.room_count, 2);
  EXPECT_DOUBLE_EQ(s.room_accuracy, 0.5);  // kitchen=kitchen, kitchen!=bedroom
  EXPECT_EQ(s.distinct, 3);
  EXPECT_EQ(s.vocabulary, 8);  // turn left into the kitchen to go right
  EXPECT_EQ(ScoreLanguage({}, {}, rooms).count, 0);
}

}  // namespace
}  // namespace navchat::sim
