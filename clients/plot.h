// Line charts as PNG files (OpenCV): the evaluation's GP-per-question curves, training curves, the
// comparison figures of bench/compare_rmm_md.py (through `navchat plot`).
#ifndef NAVCHAT_CLIENTS_PLOT_H_
#define NAVCHAT_CLIENTS_PLOT_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace navchat::clients {

struct PlotSeries {
  std::string name;
  std::vector<double> x, y;  // x empty: 1, 2, ...
};

// One chart, each series a line with its points and a legend entry; written atomically.
absl::Status WriteLinePlot(const std::string& path, absl::string_view title, absl::string_view xlabel,
                           const std::vector<PlotSeries>& series);

// An RMM run's progress.jsonl (agents/rmm.h) as its training curve: the games' reward and the
// validation GP against the iteration (left), the loss terms (right); below them, when the run logged
// its speaker's language, the words said at validation and their BLEU (identical states, people).
absl::Status WriteTrainingCurve(const std::string& progress_jsonl, const std::string& png);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_PLOT_H_
