// navchat-train (also `navchat train`): pretrains the navigator or the speaker on CVDN-format episodes.
// One JSON line per log interval; the checkpoint folder is rewritten at each (atomically).
#include <iostream>

#include "CLI/CLI.hpp"
#include "absl/strings/str_cat.h"
#include "agents/models.h"
#include "agents/training.h"
#include "nlohmann/json.hpp"
#include "simulator/features.h"
#include "simulator/world.h"

namespace {

using navchat::agents::History;
namespace agents = navchat::agents;
namespace sim = navchat::sim;

int Fail(const absl::Status& st) {
  std::cerr << "navchat-train: " << st.message() << '\n';
  return 1;
}

struct Common {
  std::string data;
  std::vector<std::string> episode_files;
  std::string vocab_path, features_tsv, out;
  int min_count = 5;
  agents::TrainOptions options;
  void Add(CLI::App* cmd) {
    cmd->add_option("--data", data, "data root (matterport/connectivity, cvdn/): ../shared/data or a generated world")
        ->required();
    cmd->add_option("--episodes", episode_files, "CVDN or NDH files to train on (default: DATA/cvdn/train.json)");
    cmd->add_option("--vocab", vocab_path, "a vocabulary file (default: built from the training dialogues)");
    cmd->add_option("--min-count", min_count, "words kept in a built vocabulary")->capture_default_str();
    cmd->add_option("--features", features_tsv, "precomputed-feature TSV (default: semantic features)");
    cmd->add_option("--out", options.out, "checkpoint folder")->required();
    cmd->add_option("--iterations", options.iterations)->capture_default_str();
    cmd->add_option("--batch", options.batch)->capture_default_str();
    cmd->add_option("--lr", options.learning_rate)->capture_default_str();
    cmd->add_option("--seed", options.seed)->capture_default_str();
    cmd->add_option("--log-every", options.log_every)->capture_default_str();
    cmd->add_flag("--resume", options.resume, "continue the run in --out from its last checkpoint");
  }
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"navchat-train: pretrain the navigator or the speaker (LibTorch, CPU)"};
  app.require_subcommand(1);
  Common nav, spk;
  std::string history_name = "all", feedback_name = "sample";
  auto* navigator = app.add_subcommand("navigator", "cross-entropy on shortest-path actions, student forcing");
  nav.Add(navigator);
  navigator->add_option("--history", history_name, "target | last-qa | all")->capture_default_str();
  navigator->add_option("--feedback", feedback_name, "sample (student forcing) | teacher | argmax")->capture_default_str();
  navigator->add_option("--max-steps", nav.options.max_steps)->capture_default_str();
  auto* speaker = app.add_subcommand("speaker", "cross-entropy on the dialogues' questions and answers");
  spk.Add(speaker);
  CLI11_PARSE(app, argc, argv);
  Common& c = *navigator ? nav : spk;

  absl::StatusOr<std::shared_ptr<const sim::World>> world =
      sim::LoadWorld({.connectivity_dir = c.data + "/matterport/connectivity", .annotations_dir = c.data + "/cvdn"});
  if (!world.ok()) return Fail(world.status());
  if (c.episode_files.empty()) c.episode_files.push_back(c.data + "/cvdn/train.json");
  std::vector<sim::Episode> episodes;
  for (const std::string& f : c.episode_files) {
    absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f, **world);
    if (!eps.ok()) return Fail(eps.status());
    episodes.insert(episodes.end(), eps->begin(), eps->end());
  }
  std::unique_ptr<sim::FeatureStore> features;
  if (c.features_tsv.empty()) {
    features = sim::FeatureStore::Semantic(*world);
  } else {
    absl::StatusOr<std::unique_ptr<sim::FeatureStore>> tsv = sim::FeatureStore::ReadTsv(c.features_tsv);
    if (!tsv.ok()) return Fail(tsv.status());
    features = *std::move(tsv);
  }
  absl::StatusOr<agents::Vocab> vocab = [&]() -> absl::StatusOr<agents::Vocab> {
    if (!c.vocab_path.empty()) return agents::Vocab::Load(c.vocab_path);
    return agents::BuildVocab(episodes, c.min_count);
  }();
  if (!vocab.ok()) return Fail(vocab.status());
  agents::ModelSizes sizes;
  sizes.vocab = vocab->size();
  sizes.feature = features->dim();
  c.options.data_description = absl::StrCat(c.data, " ", c.episode_files[0], c.episode_files.size() > 1 ? " …" : "");
  auto log = [](const agents::TrainLog& l) {
    std::cout << nlohmann::json{{"iteration", l.iteration}, {"loss", l.loss}, {"examples_per_s", l.examples_per_second}}.dump()
              << std::endl;
  };
  absl::StatusOr<double> loss;
  if (*navigator) {
    absl::StatusOr<History> history = agents::ParseHistory(history_name);
    if (!history.ok()) return Fail(history.status());
    absl::StatusOr<agents::Feedback> feedback = agents::ParseFeedback(feedback_name);
    if (!feedback.ok()) return Fail(feedback.status());
    c.options.feedback = *feedback;
    const std::vector<agents::NavExample> examples = agents::NavigatorExamples(episodes, **world, *vocab, *history);
    agents::Navigator model(sizes);
    loss = agents::TrainNavigator(model, *vocab, *features, examples, c.options, *history, log);
  } else {
    absl::StatusOr<std::vector<agents::SpeakerExample>> examples =
        agents::SpeakerExamples(episodes, **world, *features, *vocab);
    if (!examples.ok()) return Fail(examples.status());
    agents::Speaker model(sizes);
    loss = agents::TrainSpeaker(model, *vocab, *examples, c.options, features->kind(), log);
  }
  if (!loss.ok()) return Fail(loss.status());
  std::cout << nlohmann::json{{"done", c.options.out}, {"loss", *loss}}.dump() << std::endl;
  return 0;
}
