#include "clients/plot.h"

#include <algorithm>
#include <fstream>
#include <iterator>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "nlohmann/json.hpp"
#include "simulator/metrics.h"

namespace navchat::clients {
namespace {

double X(const PlotSeries& s, size_t k) { return s.x.empty() ? static_cast<double>(k + 1) : s.x[k]; }

// Draws the series into `img`'s rectangle [x0, x0 + w) x [0, h).
void Draw(cv::Mat& img, int x0, int w, int h, absl::string_view title, absl::string_view xlabel,
          const std::vector<PlotSeries>& series) {
  const int left = x0 + 60, right = x0 + w - 200, top = 34, bottom = h - 50;
  double xlo = 1e300, xhi = -1e300, ylo = 0, yhi = 1e-9;
  for (const PlotSeries& s : series) {
    for (size_t k = 0; k < s.y.size(); ++k) {
      xlo = std::min(xlo, X(s, k));
      xhi = std::max(xhi, X(s, k));
      ylo = std::min(ylo, s.y[k]);
      yhi = std::max(yhi, s.y[k]);
    }
  }
  if (xlo > xhi) xlo = xhi = 1;
  if (xhi == xlo) xhi = xlo + 1;
  yhi += (yhi - ylo) * 0.05;
  auto px = [&](double x) { return left + static_cast<int>((right - left) * (x - xlo) / (xhi - xlo)); };
  auto py = [&](double y) { return bottom - static_cast<int>((bottom - top) * (y - ylo) / (yhi - ylo)); };
  const cv::Scalar black(0, 0, 0);
  cv::line(img, {left, py(ylo)}, {left, py(yhi)}, black);
  cv::line(img, {left, py(std::max(ylo, 0.0))}, {right, py(std::max(ylo, 0.0))}, black);
  for (int i = 0; i <= 4; ++i) {
    const double y = ylo + (yhi - ylo) * i / 4, x = xlo + (xhi - xlo) * i / 4;
    cv::putText(img, absl::StrFormat("%.3g", y), {x0 + 6, py(y) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.38, black);
    cv::putText(img, absl::StrFormat("%.4g", x), {px(x) - 8, bottom + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.38, black);
  }
  cv::putText(img, std::string(title), {left, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, black);
  cv::putText(img, std::string(xlabel), {(left + right) / 2 - 30, h - 12}, cv::FONT_HERSHEY_SIMPLEX, 0.5, black);
  // BGR; twelve that stay apart (a comparison of models on two splits has more than six lines).
  const cv::Scalar colours[] = {{200, 80, 30},  {40, 160, 40},  {30, 30, 200},  {140, 0, 140},
                                {0, 140, 140},  {90, 90, 90},   {0, 140, 255},  {220, 190, 0},
                                {180, 105, 255}, {40, 70, 120}, {100, 20, 20},  {0, 230, 150}};
  for (size_t i = 0; i < series.size(); ++i) {
    const PlotSeries& s = series[i];
    const cv::Scalar c = colours[i % std::size(colours)];
    for (size_t k = 0; k < s.y.size(); ++k) {
      const cv::Point p{px(X(s, k)), py(s.y[k])};
      if (k > 0) cv::line(img, {px(X(s, k - 1)), py(s.y[k - 1])}, p, c, 2, cv::LINE_AA);
      if (s.y.size() <= 60) cv::circle(img, p, 3, c, cv::FILLED, cv::LINE_AA);
    }
    cv::putText(img, s.name, {right + 12, top + 16 + 20 * static_cast<int>(i)}, cv::FONT_HERSHEY_SIMPLEX, 0.45, c, 1,
                cv::LINE_AA);
  }
}

absl::Status Write(const std::string& path, const cv::Mat& img) {
  std::vector<uchar> png;
  if (!cv::imencode(".png", img, png)) return absl::InternalError(absl::StrCat(path, ": PNG encoding failed"));
  return sim::WriteFileAtomically(path, absl::string_view(reinterpret_cast<const char*>(png.data()), png.size()));
}

}  // namespace

absl::Status WriteLinePlot(const std::string& path, absl::string_view title, absl::string_view xlabel,
                           const std::vector<PlotSeries>& series) {
  for (const PlotSeries& s : series) {
    if (!s.x.empty() && s.x.size() != s.y.size()) {
      return absl::InvalidArgumentError(absl::StrCat("series ", s.name, ": ", s.x.size(), " x values, ", s.y.size(), " y"));
    }
  }
  cv::Mat img(440, 760, CV_8UC3, cv::Scalar(255, 255, 255));
  Draw(img, 0, 760, 440, title, xlabel, series);
  return Write(path, img);
}

absl::Status WriteTrainingCurve(const std::string& progress, const std::string& png) {
  std::ifstream in(progress);
  if (!in) return absl::NotFoundError(absl::StrCat(progress, ": cannot open"));
  PlotSeries reward{"games' GP"}, val{"val GP"}, ce{"CE"}, actor{"actor"}, critic{"critic"}, speaker{"speaker CE"},
      kl{"speaker KL"};
  // The speaker's language at each validation (agents/rmm.h LanguageValidation).
  PlotSeries words{"games' words"}, identical_words{"words, same states"}, distinct{"answers differ (%)"};
  PlotSeries bleu_a{"answers, same states"}, bleu_q{"questions, same st."}, human_a{"answers vs human"},
      human_q{"questions vs human"};
  int line_no = 0;
  for (std::string line; std::getline(in, line);) {
    ++line_no;
    const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object() || !j.contains("iteration")) {
      return absl::InvalidArgumentError(absl::StrCat(progress, ":", line_no, ": not a progress line"));
    }
    const double it = j["iteration"].get<double>();
    auto add = [&](PlotSeries& s, const char* field, double scale = 1) {
      if (j.contains(field) && j[field].is_number()) {
        s.x.push_back(it);
        s.y.push_back(scale * j[field].get<double>());
      }
    };
    add(reward, "reward");
    add(val, "val_gp");
    add(ce, "ce");
    add(actor, "actor");
    add(critic, "critic");
    add(speaker, "speaker_ce");
    if (j.value("speaker_kl", 0.0) != 0) add(kl, "speaker_kl");
    add(words, "val_vocabulary");
    add(identical_words, "val_identical_vocabulary");
    add(distinct, "val_distinct_answers_a_game", 100);
    add(bleu_a, "val_bleu_answers");
    add(bleu_q, "val_bleu_questions");
    add(human_a, "val_human_bleu_answers");
    add(human_q, "val_human_bleu_questions");
  }
  std::vector<PlotSeries> losses = {ce, actor, critic, speaker};
  if (!kl.y.empty()) losses.push_back(kl);
  const bool language = !words.y.empty();
  cv::Mat img(language ? 880 : 440, 1400, CV_8UC3, cv::Scalar(255, 255, 255));
  Draw(img, 0, 700, 440, "goal progress (m)", "iteration", {reward, val});
  Draw(img, 700, 700, 440, "loss terms (a game)", "iteration", losses);
  if (language) {
    cv::Mat below = img(cv::Rect(0, 440, 1400, 440));
    Draw(below, 0, 700, 440, "the speaker's words at validation", "iteration", {words, identical_words, distinct});
    std::vector<PlotSeries> bleu;
    for (const PlotSeries* s : {&bleu_a, &bleu_q, &human_a, &human_q}) {
      if (!s->y.empty()) bleu.push_back(*s);
    }
    Draw(below, 700, 700, 440, "BLEU at validation", "iteration", bleu);
  }
  return Write(png, img);
}

}  // namespace navchat::clients
