// The training curve of an RMM run's progress.jsonl: its language panels appear when the run logged
// the speaker's language, and a malformed line is refused naming the file and line.
#include "clients/plot.h"

#include <filesystem>
#include <fstream>

#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace navchat::clients {
namespace {

std::string Dir() {
  const std::string dir = std::filesystem::temp_directory_path() / absl::StrCat("navchat-plot-", ::getpid());
  std::filesystem::create_directories(dir);
  return dir;
}

// Pixels of the image's rectangle that are not white.
int Inked(const cv::Mat& img, const cv::Rect& r) {
  int n = 0;
  const cv::Mat part = img(r);
  for (int y = 0; y < part.rows; ++y) {
    for (int x = 0; x < part.cols; ++x) n += part.at<cv::Vec3b>(y, x) != cv::Vec3b(255, 255, 255) ? 1 : 0;
  }
  return n;
}

TEST(TrainingCurveTest, LanguagePanelsAppearWhenTheRunLoggedTheSpeakersLanguage) {
  const std::string dir = Dir();
  {
    std::ofstream out(dir + "/plain.jsonl");
    out << R"({"iteration": 0, "val_gp": 1.5})" << "\n"
        << R"({"iteration": 1, "reward": 2.0, "ce": 30, "actor": 5, "critic": 40, "speaker_ce": 1.2})" << "\n"
        << R"({"iteration": 2, "reward": 2.5, "ce": 28, "actor": 4, "critic": 35, "speaker_ce": 1.1, "val_gp": 2.1})" << "\n";
    std::ofstream lang(dir + "/language.jsonl");
    lang << R"({"iteration": 0, "val_gp": 1.5, "val_vocabulary": 120, "val_identical_vocabulary": 90, "val_distinct_answers_a_game": 0.8, "val_bleu_answers": 31, "val_bleu_questions": 12, "val_human_bleu_answers": 3.1})" << "\n"
         << R"({"iteration": 1, "reward": 2.0, "ce": 30, "actor": 5, "critic": 40, "speaker_ce": 1.2, "speaker_kl": 0.05})" << "\n"
         << R"({"iteration": 2, "reward": 2.5, "ce": 28, "actor": 4, "critic": 35, "speaker_ce": 1.1, "speaker_kl": 0.08, "val_gp": 2.1, "val_vocabulary": 80, "val_identical_vocabulary": 70, "val_distinct_answers_a_game": 0.5, "val_bleu_answers": 29, "val_bleu_questions": 11, "val_human_bleu_answers": 2.9})" << "\n";
  }
  ASSERT_TRUE(WriteTrainingCurve(dir + "/plain.jsonl", dir + "/plain.png").ok());
  ASSERT_TRUE(WriteTrainingCurve(dir + "/language.jsonl", dir + "/language.png").ok());
  const cv::Mat plain = cv::imread(dir + "/plain.png"), language = cv::imread(dir + "/language.png");
  ASSERT_FALSE(plain.empty());
  ASSERT_FALSE(language.empty());
  EXPECT_EQ(plain.rows, 440) << "no language logged: the two panels only";
  EXPECT_EQ(language.rows, 880);
  EXPECT_EQ(language.cols, 1400);
  // Both lower panels hold lines, not only their frames: more ink than an empty chart's axes and title.
  const cv::Mat empty_chart = cv::imread(dir + "/plain.png");
  const int axes = Inked(empty_chart, cv::Rect(0, 0, 700, 440)) / 4;
  EXPECT_GT(Inked(language, cv::Rect(0, 440, 700, 440)), axes);
  EXPECT_GT(Inked(language, cv::Rect(700, 440, 700, 440)), axes);
  // A line that is not a progress line is refused, naming the file and the line.
  {
    std::ofstream bad(dir + "/bad.jsonl");
    bad << R"({"iteration": 0, "val_gp": 1.5})" << "\n" << "not json\n";
  }
  const absl::Status st = WriteTrainingCurve(dir + "/bad.jsonl", dir + "/bad.png");
  EXPECT_THAT(std::string(st.message()), ::testing::HasSubstr("bad.jsonl:2"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.png")) << "nothing half-written";
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace navchat::clients
