// navchat-train (also `navchat train`): pretrains the navigator or the speaker on CVDN-format episodes.
// One JSON line per log interval; the checkpoint folder is rewritten at each (atomically).
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "CLI/CLI.hpp"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "engine/game.h"
#include "engine/grpc_ports.h"
#include "rpc/channel.h"
#include "rpc/serve.h"
#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "agents/blas.h"
#include "agents/distributed.h"
#include "agents/models.h"
#include "agents/rmm.h"
#include "agents/training.h"
#include "nlohmann/json.hpp"
#include "simulator/features.h"
#include "simulator/metrics.h"
#include "simulator/world.h"

namespace {

using navchat::agents::History;
namespace agents = navchat::agents;
namespace sim = navchat::sim;
namespace v1 = navchat::v1;
namespace engine = navchat::engine;

int Fail(const absl::Status& st) {
  std::cerr << "navchat-train: " << st.message() << '\n';
  return 1;
}

struct Common {
  std::string data;
  std::vector<std::string> episode_files, vocab_files;
  std::string vocab_path, features_tsv, out, init;
  int min_count = 5;
  int64_t hidden = 0;  // 0: --init's, else the reference's 512
  agents::TrainOptions options;
  void Add(CLI::App* cmd) {
    cmd->add_option("--data", data, "data root (matterport/connectivity, cvdn/): ../shared/data or a generated world")
        ->required();
    cmd->add_option("--episodes", episode_files, "CVDN or NDH files to train on (default: DATA/cvdn/train.json)");
    cmd->add_option("--vocab", vocab_path, "a vocabulary file (default: --init's, or built from the training dialogues)");
    cmd->add_option("--vocab-episodes", vocab_files,
                    "more CVDN or NDH files whose words go into a built vocabulary (not trained on)");
    cmd->add_option("--init", init, "a checkpoint of the same kind to start from (fine-tuning): its weights and vocabulary");
    cmd->add_option("--min-count", min_count, "words kept in a built vocabulary")->capture_default_str();
    cmd->add_option("--features", features_tsv, "precomputed-feature TSV (default: semantic features)");
    cmd->add_option("--out", options.out, "checkpoint folder")->required();
    cmd->add_option("--iterations", options.iterations)->capture_default_str();
    cmd->add_option("--batch", options.batch)->capture_default_str();
    cmd->add_option("--lr", options.learning_rate)->capture_default_str();
    cmd->add_option("--seed", options.seed)->capture_default_str();
    cmd->add_option("--log-every", options.log_every)->capture_default_str();
    cmd->add_option("--hidden", hidden,
                    "the LSTMs' hidden size (default: --init's, else the reference's 512; smaller trains faster)")
        ->check(CLI::Range(int64_t{8}, int64_t{4096}));
    cmd->add_flag("--resume", options.resume, "continue the run in --out from its last checkpoint");
  }
};

absl::StatusOr<std::unique_ptr<sim::FeatureStore>> Features(const std::shared_ptr<const sim::World>& world,
                                                             const std::string& tsv) {
  if (tsv.empty()) return sim::FeatureStore::Semantic(world);
  return sim::FeatureStore::ReadTsv(tsv);
}

// The room types of the houses, as the guides name them (what sim::ScoreLanguage counts as a room).
absl::flat_hash_set<std::string> RoomWords(const sim::World& world) {
  absl::flat_hash_set<std::string> rooms;
  for (const auto& scene : world.scenes()) {
    for (const sim::Room& room : scene->rooms()) {
      if (!room.category.empty()) rooms.insert(absl::AsciiStrToLower(room.category));
    }
  }
  return rooms;
}

nlohmann::json BleuJson(const agents::SpeakerBleuResult& r) {
  auto scores = [](const sim::LanguageScores& s) {
    return nlohmann::json{{"exact_match", s.exact_match},   {"direction_accuracy", s.direction_accuracy},
                          {"direction_count", s.direction_count}, {"room_accuracy", s.room_accuracy},
                          {"room_count", s.room_count},     {"distinct", s.distinct},
                          {"vocabulary", s.vocabulary},     {"distinct_1", s.distinct_1},
                          {"distinct_2", s.distinct_2}};
  };
  return {{"questions", r.question_count},
          {"answers", r.answer_count},
          {"bleu_questions", 100 * r.questions},
          {"bleu_answers", 100 * r.answers},
          {"question_scores", scores(r.question_scores)},
          {"answer_scores", scores(r.answer_scores)}};
}

// The houses nothing may be trained on: DATA/matterport/splits.json's val_unseen and test scans (the
// Matterport3D convention); empty when the data root has no such file (a generated world).
absl::StatusOr<absl::flat_hash_map<std::string, std::string>> HeldOutHouses(const std::string& data) {
  absl::flat_hash_map<std::string, std::string> out;
  const std::string path = data + "/matterport/splits.json";
  std::ifstream in(path);
  if (!in) return out;
  const nlohmann::json j = nlohmann::json::parse(in, nullptr, false);
  if (!j.is_object()) return absl::InvalidArgumentError(absl::StrCat(path, ": not a JSON object of splits"));
  for (const char* split : {"val_unseen", "test"}) {
    if (!j.contains(split)) continue;
    if (!j[split].is_array()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", split, ": not a list of scans"));
    for (const nlohmann::json& scan : j[split]) {
      if (!scan.is_string()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", split, ": not a list of scans"));
      out[scan.get<std::string>()] = split;
    }
  }
  return out;
}

// InvalidArgument naming the file and episode of the first training episode in a held-out house.
absl::Status CheckTrainingHouses(const std::string& file, const std::vector<sim::Episode>& episodes,
                                 const absl::flat_hash_map<std::string, std::string>& held_out, const std::string& data,
                                 const char* never = "never trained on") {
  for (size_t i = 0; i < episodes.size(); ++i) {
    auto it = held_out.find(episodes[i].view.scan);
    if (it != held_out.end()) {
      return absl::InvalidArgumentError(absl::StrCat(file, ": [", i, "] (", episodes[i].view.id, "): scan ", it->first,
                                                     " is a ", it->second, " house (", data,
                                                     "/matterport/splits.json): ", never));
    }
  }
  return absl::OkStatus();
}

// `bleu`: a speaker checkpoint's greedy questions and answers against the episodes' dialogue.
int RunBleu(const std::string& data, const std::string& speaker, const std::vector<std::string>& files,
            const std::string& features_tsv, const std::string& pairs_path) {
  absl::StatusOr<agents::Manifest> manifest = agents::ReadManifest(speaker);
  if (!manifest.ok()) return Fail(manifest.status());
  if (manifest->kind != "speaker") {
    return Fail(absl::InvalidArgumentError(absl::StrCat("--speaker ", speaker, ": a ", manifest->kind, " checkpoint")));
  }
  absl::StatusOr<agents::Vocab> vocab = agents::Vocab::Load(speaker + "/vocab.txt");
  if (!vocab.ok()) return Fail(vocab.status());
  absl::StatusOr<std::shared_ptr<const sim::World>> world =
      sim::LoadWorld({.connectivity_dir = data + "/matterport/connectivity", .annotations_dir = data + "/cvdn"});
  if (!world.ok()) return Fail(world.status());
  absl::StatusOr<std::unique_ptr<sim::FeatureStore>> features = Features(*world, features_tsv);
  if (!features.ok()) return Fail(features.status());
  if ((*features)->dim() != manifest->sizes.feature) {
    return Fail(absl::InvalidArgumentError(absl::StrCat("--speaker ", speaker, ": trained on ", manifest->sizes.feature,
                                                        "-d features, these are ", (*features)->dim(), "-d")));
  }
  std::vector<sim::Episode> episodes;
  for (const std::string& f : files) {
    absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f, **world);
    if (!eps.ok()) return Fail(eps.status());
    episodes.insert(episodes.end(), eps->begin(), eps->end());
  }
  absl::StatusOr<agents::AnswerViews> views = agents::CheckpointAnswerViews(speaker, *manifest, features->get());
  if (!views.ok()) return Fail(views.status());
  absl::StatusOr<std::vector<agents::SpeakerExample>> examples =
      agents::SpeakerExamples(episodes, **world, **features, *vocab, *views);
  if (!examples.ok()) return Fail(examples.status());
  agents::Speaker model(manifest->sizes);
  if (absl::Status st = agents::LoadWeights(speaker, *model); !st.ok()) return Fail(st);
  const agents::SpeakerBleuResult r = agents::SpeakerBleu(model, *vocab, *examples, 40, RoomWords(**world));
  if (!pairs_path.empty()) {  // every example: what the speaker said and what it was to say
    std::string text;
    for (size_t i = 0; i < examples->size(); ++i) {
      text += nlohmann::json{{"question", (*examples)[i].question},
                             {"reference", (*examples)[i].reference},
                             {"hypothesis", r.hypotheses[i]}}
                  .dump() +
              "\n";
    }
    if (absl::Status st = sim::WriteFileAtomically(pairs_path, text); !st.ok()) return Fail(st);
  }
  // At each exchange of the episodes, from the state it was said in: the speaker's greedy question and
  // answer against the episode's own (scripted games: the scripted questioner's and guide's).
  nlohmann::json out = BleuJson(r);
  out["speaker"] = speaker;
  out["episodes"] = files;
  std::cout << out.dump() << std::endl;
  return 0;
}


struct RmmFlags {
  std::string data, navigator, speaker, out, features_tsv, val_file, history_name, human_val_file;
  std::string master_addr;
  int master_port = -1, rank = -1, world_size = -1;
  std::string sim, sim_tokens, guide_name = "guide";
  double rendezvous_timeout = 300;
  std::vector<std::string> episode_files, speaker_files;
  int branches = 3;
  agents::RmmOptions options;
  bool no_speaker = false;
};

absl::StatusOr<std::vector<sim::Episode>> LoadAll(const std::vector<std::string>& files, const sim::World& world) {
  std::vector<sim::Episode> out;
  for (const std::string& f : files) {
    absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f, world);
    if (!eps.ok()) return eps.status();
    out.insert(out.end(), eps->begin(), eps->end());
  }
  return out;
}

// What `rmm` and `da` start from: the pretrained pair, checked against each other, and the data.
struct SelfPlay {
  std::shared_ptr<const sim::World> world;
  std::shared_ptr<const sim::FeatureStore> features;
  agents::Manifest navigator_manifest, speaker_manifest;
  std::unique_ptr<agents::Vocab> vocab;
  History history = History::kAllQa;
  std::vector<sim::Episode> train, val;
  std::vector<agents::SpeakerExample> speaker_examples;
};

absl::StatusOr<SelfPlay> LoadSelfPlay(RmmFlags& f) {
  auto checkpoint = [](const std::string& flag, const std::string& dir,
                       const std::string& kind) -> absl::StatusOr<agents::Manifest> {
    absl::StatusOr<agents::Manifest> m = agents::ReadManifest(dir);
    if (!m.ok()) return absl::InvalidArgumentError(absl::StrCat(flag, " ", dir, ": ", m.status().message()));
    if (m->kind != kind) {
      return absl::InvalidArgumentError(absl::StrCat(flag, " ", dir, ": a ", m->kind, " checkpoint, not a ", kind));
    }
    return m;
  };
  SelfPlay p;
  absl::StatusOr<agents::Manifest> nav_m = checkpoint("--navigator", f.navigator, "navigator");
  if (!nav_m.ok()) return nav_m.status();
  absl::StatusOr<agents::Manifest> spk_m = checkpoint("--speaker", f.speaker, "speaker");
  if (!spk_m.ok()) return spk_m.status();
  absl::StatusOr<agents::Vocab> vocab = agents::Vocab::Load(f.navigator + "/vocab.txt");
  if (!vocab.ok()) return vocab.status();
  absl::StatusOr<agents::Vocab> spk_vocab = agents::Vocab::Load(f.speaker + "/vocab.txt");
  if (!spk_vocab.ok()) return spk_vocab.status();
  if (vocab->tokens() != spk_vocab->tokens()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--navigator ", f.navigator, " (", vocab->size(), " words) and --speaker ", f.speaker, " (", spk_vocab->size(),
        " words) have different vocabularies: pretrain both with the same --vocab"));
  }
  if (f.history_name.empty()) f.history_name = nav_m->history;
  absl::StatusOr<History> history = agents::ParseHistory(f.history_name);
  if (!history.ok()) return absl::InvalidArgumentError(absl::StrCat("--history: ", history.status().message()));
  if (f.history_name != nav_m->history) {
    return absl::InvalidArgumentError(absl::StrCat("--history ", f.history_name, ": --navigator ", f.navigator,
                                                   " was pretrained under ", nav_m->history));
  }
  absl::StatusOr<std::shared_ptr<const sim::World>> world =
      sim::LoadWorld({.connectivity_dir = f.data + "/matterport/connectivity", .annotations_dir = f.data + "/cvdn"});
  if (!world.ok()) return world.status();
  absl::StatusOr<std::unique_ptr<sim::FeatureStore>> loaded = Features(*world, f.features_tsv);
  if (!loaded.ok()) return loaded.status();
  std::shared_ptr<const sim::FeatureStore> features = *std::move(loaded);
  for (const auto& [flag, m] : {std::pair{"--navigator", &*nav_m}, std::pair{"--speaker", &*spk_m}}) {
    if (m->sizes.feature != features->dim()) {
      return absl::InvalidArgumentError(absl::StrCat(flag, ": trained on ", m->sizes.feature, "-d ", m->feature_kind,
                                                     " features, these are ", features->dim(), "-d ", features->kind()));
    }
  }
  absl::StatusOr<agents::AnswerViews> views = agents::CheckpointAnswerViews(f.speaker, *spk_m, features.get());
  if (!views.ok()) return views.status();
  if (f.episode_files.empty()) f.episode_files.push_back(f.data + "/cvdn/train.json");
  if (f.speaker_files.empty()) f.speaker_files = f.episode_files;
  if (f.val_file.empty() && std::filesystem::exists(f.data + "/cvdn/val_seen.json")) f.val_file = f.data + "/cvdn/val_seen.json";
  absl::StatusOr<std::vector<sim::Episode>> train = LoadAll(f.episode_files, **world);
  if (!train.ok()) return train.status();
  absl::StatusOr<std::vector<sim::Episode>> val =
      f.val_file.empty() ? std::vector<sim::Episode>{} : LoadAll({f.val_file}, **world);
  if (!val.ok()) return val.status();
  absl::StatusOr<std::vector<sim::Episode>> speaker_eps = LoadAll(f.speaker_files, **world);
  if (!speaker_eps.ok()) return speaker_eps.status();
  absl::StatusOr<std::vector<agents::SpeakerExample>> speaker_examples =
      agents::SpeakerExamples(*speaker_eps, **world, *features, *vocab, *views);
  if (!speaker_examples.ok()) return speaker_examples.status();
  nav_m->init = f.navigator;
  spk_m->init = f.speaker;
  p.world = *world;
  p.features = features;
  p.navigator_manifest = *nav_m;
  p.speaker_manifest = *spk_m;
  p.vocab = std::make_unique<agents::Vocab>(*std::move(vocab));
  p.history = *history;
  p.train = *std::move(train);
  p.val = *std::move(val);
  p.speaker_examples = *std::move(speaker_examples);
  return p;
}

// The games on a running navchat-sim (--sim): its navigator, guide and evaluator credentials from
// --sim-tokens (navchat up's tokens.json). Checked before training: the server answers, and holds the
// first training game and the first validation game (the ids of the --data files).
absl::StatusOr<agents::RmmSimulator> RemoteSimulator(const RmmFlags& f, const SelfPlay& p) {
  static std::vector<std::unique_ptr<navchat::engine::GrpcSimulator>> ports;  // live as long as the process
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel = navchat::rpc::MakeChannel(f.sim);
  if (!channel.ok()) return channel.status();
  agents::RmmSimulator out;
  out.guide_name = f.guide_name;
  std::vector<engine::SimulatorPort**> slots = {&out.navigator, &out.guide, &out.evaluator};
  const char* roles[] = {"navigator", "guide", "evaluator"};
  for (int k = 0; k < 3; ++k) {
    absl::StatusOr<std::string> token = navchat::rpc::ReadCredential("", f.sim_tokens, roles[k]);
    if (!token.ok()) return absl::InvalidArgumentError(absl::StrCat("--sim-tokens: ", token.status().message()));
    ports.push_back(std::make_unique<navchat::engine::GrpcSimulator>(*channel, *token));
    *slots[k] = ports.back().get();
  }
  navchat::engine::GrpcSimulator probe(*channel, *navchat::rpc::ReadCredential("", f.sim_tokens, "navigator"),
                                       absl::Seconds(15));
  for (const std::vector<sim::Episode>* games : {&p.train, &p.val}) {
    if (games->empty()) continue;
    const std::string& id = games->front().view.id;
    absl::StatusOr<v1::Observation> o = probe.Start(id, f.guide_name, "");
    if (!o.ok()) {
      const bool away = o.status().code() == absl::StatusCode::kDeadlineExceeded ||
                        o.status().code() == absl::StatusCode::kUnavailable;
      return absl::Status(o.status().code(),
                          away ? absl::StrCat("--sim ", f.sim, ": not reachable in 15 s (", o.status().message(), ")")
                               : absl::StrCat("--sim ", f.sim, ": game ", id, " of ",
                                              games == &p.train ? "--episodes" : "--val", ": ", o.status().message()));
    }
    (void)probe.Close({o->session_id()});
  }
  return out;
}

absl::StatusOr<std::unique_ptr<agents::RmmTrainer>> MakeTrainer(RmmFlags& f, SelfPlay& p) {
  agents::Navigator navigator(p.navigator_manifest.sizes);
  if (absl::Status st = agents::LoadWeights(f.navigator, *navigator); !st.ok()) return st;
  agents::Speaker speaker(p.speaker_manifest.sizes);
  if (absl::Status st = agents::LoadWeights(f.speaker, *speaker); !st.ok()) return st;
  f.options.out = f.out;
  f.options.history = p.history;
  f.options.game.set_branches(f.branches);
  f.options.train_speaker = !f.no_speaker;
  f.options.data_description = absl::StrCat(f.data, ": ", absl::StrJoin(f.episode_files, ", "));
  std::optional<agents::RmmSimulator> remote;
  if (!f.sim.empty()) {
    absl::StatusOr<agents::RmmSimulator> r = RemoteSimulator(f, p);
    if (!r.ok()) return r.status();
    remote = *r;
  }
  return agents::RmmTrainer::Create(p.world, p.features, p.train, p.val, p.speaker_examples, std::move(navigator),
                                    p.navigator_manifest, std::move(speaker), p.speaker_manifest, *p.vocab, f.options,
                                    remote);
}

// What RMM's validations score of the speaker's language: the validation games' exchanges (their states
// and words; scripted games: the template's) and --human-val's held-out human dialogues, neither in a
// val_unseen or test house (validation steers the run).
absl::StatusOr<agents::LanguageValidation> RmmLanguage(const RmmFlags& f, const SelfPlay& p) {
  agents::LanguageValidation out;
  out.rooms = RoomWords(*p.world);
  absl::StatusOr<absl::flat_hash_map<std::string, std::string>> held_out = HeldOutHouses(f.data);
  if (!held_out.ok()) return held_out.status();
  absl::StatusOr<agents::AnswerViews> views = agents::CheckpointAnswerViews(f.speaker, p.speaker_manifest, p.features.get());
  if (!views.ok()) return views.status();
  auto examples = [&](const std::string& file, const std::vector<sim::Episode>& eps,
                      std::vector<agents::SpeakerExample>& into) -> absl::Status {
    if (absl::Status st = CheckTrainingHouses(file, eps, *held_out, f.data, "never validated on"); !st.ok()) return st;
    absl::StatusOr<std::vector<agents::SpeakerExample>> made =
        agents::SpeakerExamples(eps, *p.world, *p.features, *p.vocab, *views);
    if (!made.ok()) return absl::InvalidArgumentError(absl::StrCat(file, ": ", made.status().message()));
    into = *std::move(made);
    return absl::OkStatus();
  };
  if (!p.val.empty()) {
    const size_t n = f.options.val_games > 0 ? std::min<size_t>(p.val.size(), f.options.val_games) : p.val.size();
    const std::vector<sim::Episode> played(p.val.begin(), p.val.begin() + static_cast<std::ptrdiff_t>(n));
    if (absl::Status st = examples(absl::StrCat("--val ", f.val_file), played, out.identical); !st.ok()) return st;
  }
  if (!f.human_val_file.empty()) {
    absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f.human_val_file, *p.world);
    if (!eps.ok()) return absl::InvalidArgumentError(absl::StrCat("--human-val: ", eps.status().message()));
    if (absl::Status st = examples(absl::StrCat("--human-val ", f.human_val_file), *eps, out.human); !st.ok()) return st;
    if (out.human.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("--human-val ", f.human_val_file, ": no question-answer pairs"));
    }
  }
  return out;
}

// `rmm`: self-play fine-tuning of a pretrained navigator and speaker (agents/rmm.h).
int RunRmm(RmmFlags& f) {
  // Data-parallel when a world of more than one is asked for (torchrun's variables or the flags);
  // joined before the data loads, so a rank that cannot reach the store fails at once.
  absl::StatusOr<agents::DistributedOptions> dist =
      agents::DistributedFromEnvironment(f.master_addr, f.master_port, f.rank, f.world_size);
  if (!dist.ok()) return Fail(dist.status());
  dist->rendezvous_timeout = std::chrono::milliseconds(static_cast<int64_t>(f.rendezvous_timeout * 1000));
  std::unique_ptr<agents::DataParallel> dp;
  if (dist->world_size > 1) {
    if (f.options.batch % dist->world_size != 0) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--batch ", f.options.batch, ": must split evenly over ",
                                                          dist->world_size, " ranks")));
    }
    absl::StatusOr<std::unique_ptr<agents::DataParallel>> joined = agents::DataParallel::Connect(*dist);
    if (!joined.ok()) return Fail(joined.status());
    dp = *std::move(joined);
    std::cerr << "navchat-train: rank " << dp->rank() << " of " << dp->world_size() << " joined at "
              << dist->master_addr << ":" << dist->master_port << "\n";
  }
  absl::StatusOr<SelfPlay> p = LoadSelfPlay(f);
  if (!p.ok()) return Fail(p.status());
  std::cerr << "navchat-train: RMM on " << p->train.size() << " games, validating on " << p->val.size() << ", "
            << p->speaker_examples.size() << " speaker examples\n";
  absl::StatusOr<std::unique_ptr<agents::RmmTrainer>> trainer = MakeTrainer(f, *p);
  if (!trainer.ok()) return Fail(trainer.status());
  absl::StatusOr<agents::LanguageValidation> language = RmmLanguage(f, *p);
  if (!language.ok()) return Fail(language.status());
  (*trainer)->SetLanguageValidation(*std::move(language));
  absl::Status st = (*trainer)->Run([](const agents::RmmLog& l) {
    std::cout << l.Json() << std::endl;
    std::cerr << "navchat-train: iteration " << l.iteration << " play: " << l.play_usage << '\n';
  }, dp.get());
  if (!st.ok()) return Fail(st);
  std::cout << nlohmann::json{{"done", f.out}}.dump() << std::endl;
  return 0;
}

struct DaFlags {
  int rollouts = 3, games = 0, chunk = 16, log_every = 100;
  double lambda = 0.1;
};

// `da`: the data-augmentation baseline (paper §4): each training game played with the speaker's
// dialogue and `rollouts` rollouts at each question (one argmax, the rest sampled), the best by the
// simulator's goal progress kept; its exchanges become navigator examples, trained on for one epoch
// with loss lambda·generated + (1 − lambda)·original. The generated examples are kept in OUT.games.jsonl
// (one line a game), so an interrupted run goes on where it stopped.
int RunDa(RmmFlags& f, const DaFlags& d) {
  absl::StatusOr<SelfPlay> p = LoadSelfPlay(f);
  if (!p.ok()) return Fail(p.status());
  f.branches = 1;
  f.no_speaker = true;
  f.options.game.set_rollouts(d.rollouts);
  absl::StatusOr<std::unique_ptr<agents::RmmTrainer>> made = MakeTrainer(f, *p);
  if (!made.ok()) return Fail(made.status());
  agents::RmmTrainer& trainer = **made;
  std::vector<const sim::Episode*> games;
  for (const sim::Episode& ep : p->train) {
    if (d.games > 0 && static_cast<int>(games.size()) >= d.games) break;
    games.push_back(&ep);
  }
  absl::flat_hash_map<std::string, const sim::Episode*> by_id;
  for (const sim::Episode* ep : games) by_id[ep->view.id] = ep;
  const std::string games_file = f.out + ".games.jsonl";
  std::vector<agents::NavExample> generated;
  absl::flat_hash_set<std::string> done;
  auto add = [&](const nlohmann::json& j) -> absl::Status {
    auto it = by_id.find(j.value("game", ""));
    if (it == by_id.end()) return absl::OkStatus();  // not among this run's games
    const sim::Scene* scene = p->world->Find(it->second->view.scan);
    for (const nlohmann::json& e : j.at("examples")) {
      const std::optional<int> start = scene->Find(e.at("start").get<std::string>());
      if (!start) return absl::InvalidArgumentError(absl::StrCat(games_file, ": game ", it->first, ": unknown start"));
      std::vector<int64_t> history = e.at("history").get<std::vector<int64_t>>();  // without its padding
      if (history.size() > static_cast<size_t>(agents::kHistoryLength)) {
        return absl::InvalidArgumentError(absl::StrCat(games_file, ": game ", it->first, ": a history of ", history.size(), " ids"));
      }
      history.resize(agents::kHistoryLength, 0);
      generated.push_back({e.at("id").get<std::string>(), scene, *start, e.at("heading").get<double>(),
                           it->second->goal.end_viewpoints, std::move(history), agents::TargetObject(it->second->view.target)});
    }
    done.insert(it->first);
    return absl::OkStatus();
  };
  if (f.options.resume) {
    std::ifstream in(games_file);
    int line_no = 0;
    for (std::string line; std::getline(in, line);) {
      ++line_no;
      const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
      if (j.is_discarded()) continue;  // a line cut short by an interruption
      try {
        if (absl::Status st = add(j); !st.ok()) return Fail(st);
      } catch (const std::exception& e) {
        return Fail(absl::InvalidArgumentError(absl::StrCat(games_file, ":", line_no, ": ", e.what())));
      }
    }
  } else {
    std::ofstream(games_file, std::ios::trunc);
  }
  std::vector<const sim::Episode*> todo;
  for (const sim::Episode* ep : games) {
    if (!done.contains(ep->view.id)) todo.push_back(ep);
  }
  std::cerr << "navchat-train: DA: " << games.size() << " games (" << done.size() << " generated before), "
            << d.rollouts << " rollouts a question, lambda " << d.lambda << "\n";
  v1::GameOptions options = trainer.options().game;
  options.set_branches(1);
  options.set_rollouts(d.rollouts);
  const auto t0 = std::chrono::steady_clock::now();
  for (size_t from = 0; from < todo.size(); from += static_cast<size_t>(d.chunk)) {
    const std::vector<const sim::Episode*> chunk(todo.begin() + from,
                                                 todo.begin() + std::min(todo.size(), from + static_cast<size_t>(d.chunk)));
    std::vector<uint64_t> seeds;
    for (const sim::Episode* ep : chunk) seeds.push_back(navchat::engine::MixSeed(f.options.seed, {37, std::hash<std::string>{}(ep->view.id)}));
    absl::StatusOr<std::vector<v1::GameRecord>> records = trainer.Play(chunk, options, seeds, false);
    if (!records.ok()) return Fail(records.status());
    std::ofstream out(games_file, std::ios::app);
    for (size_t k = 0; k < chunk.size(); ++k) {
      absl::StatusOr<std::vector<agents::NavExample>> ex = trainer.Examples(*chunk[k], (*records)[k]);
      if (!ex.ok()) return Fail(ex.status());
      nlohmann::json j = {{"game", chunk[k]->view.id}, {"gp", (*records)[k].score().goal_progress()},
                          {"examples", nlohmann::json::array()}};
      for (const agents::NavExample& e : *ex) {
        j["examples"].push_back({{"id", e.id}, {"start", e.scene->viewpoint(e.start).id}, {"heading", e.heading},
                                 {"history", std::vector<int64_t>(e.history.begin(),
                                                                  std::find(e.history.begin(), e.history.end(), 0))}});
      }
      out << j.dump() << '\n';
      generated.insert(generated.end(), ex->begin(), ex->end());
    }
    out.flush();
    std::cout << nlohmann::json{{"generated_games", from + chunk.size()}, {"of", todo.size()},
                                {"examples", generated.size()},
                                {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()}}
                     .dump()
              << std::endl;
  }
  if (generated.empty()) return Fail(absl::FailedPreconditionError("DA: the games generated no exchanges"));
  const std::vector<agents::NavExample> original =
      agents::NavigatorExamples(p->train, *p->world, *p->vocab, p->history, agents::ExampleStarts::kExchange);
  agents::TrainOptions t;
  t.batch = f.options.batch;
  t.iterations = static_cast<int>((generated.size() + t.batch - 1) / t.batch);  // one epoch
  t.learning_rate = f.options.navigator_lr;
  t.seed = f.options.seed;
  t.log_every = d.log_every;
  t.out = f.out;
  t.resume = f.options.resume;
  t.examples = p->navigator_manifest.examples;
  t.init = f.navigator;
  t.data_description = absl::StrCat(f.data, ": ", absl::StrJoin(f.episode_files, ", "), " + DA (", generated.size(),
                                    " generated exchanges, lambda ", d.lambda, ")");
  std::cerr << "navchat-train: DA: " << generated.size() << " generated and " << original.size()
            << " original examples, " << t.iterations << " iterations\n";
  absl::StatusOr<double> loss = agents::TrainNavigatorMixed(
      trainer.navigator(), *p->vocab, *p->features, generated, original, d.lambda, t, p->history,
      [](const agents::TrainLog& l) {
        std::cout << nlohmann::json{{"iteration", l.iteration}, {"loss", l.loss}, {"examples_per_s", l.examples_per_second}}.dump()
                  << std::endl;
      });
  if (!loss.ok()) return Fail(loss.status());
  std::cout << nlohmann::json{{"done", f.out}, {"loss", *loss}}.dump() << std::endl;
  return 0;
}
// The flags `rmm` and `da` share: the pretrained pair, the data, the run.
void AddSelfPlayFlags(CLI::App* cmd, RmmFlags& f) {
  cmd->add_option("--data", f.data, "data root (matterport/connectivity, cvdn/)")->required();
  cmd->add_option("--navigator", f.navigator, "pretrained navigator checkpoint")->required();
  cmd->add_option("--speaker", f.speaker, "pretrained speaker checkpoint (questioner and guide)")->required();
  cmd->add_option("--history", f.history_name, "target | last-qa | all (default: the navigator's own)");
  cmd->add_option("--episodes", f.episode_files, "training games (default DATA/cvdn/train.json)");
  cmd->add_option("--features", f.features_tsv, "precomputed-feature TSV (default: semantic features)");
  cmd->add_option("--batch", f.options.batch, "rmm: games an iteration; da: examples a batch")->capture_default_str();
  cmd->add_option("--lr", f.options.navigator_lr, "navigator learning rate (Adam)")->capture_default_str();
  cmd->add_option("--seed", f.options.seed)->capture_default_str();
  cmd->add_flag("--resume", f.options.resume, "continue the run in --out from where it stopped");
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"navchat-train: pretrain the navigator or the speaker (LibTorch, CPU)"};
  app.require_subcommand(1);
  Common nav, spk;
  std::string history_name = "all", feedback_name = "sample", examples_name = "exchange";
  auto* navigator = app.add_subcommand("navigator", "cross-entropy on shortest-path actions, student forcing");
  nav.Add(navigator);
  navigator->add_option("--history", history_name, "target | last-qa | all")->capture_default_str();
  navigator->add_option("--feedback", feedback_name, "sample (student forcing) | teacher | argmax")->capture_default_str();
  navigator->add_option("--max-steps", nav.options.max_steps)->capture_default_str();
  bool target_cue = false, cue_from_init = false;
  navigator->add_flag("--target-cue", target_cue,
                      "beside each view, three numbers on the target object from the viewpoint's semantic features "
                      "(in the room, ahead, nearest in sight): what it needs to know it has arrived (default: --init's)");
  navigator->add_option("--examples", examples_name,
                        "exchange (each exchange of a game, from where it was asked, the history up to it) | game "
                        "(each game from its start with its whole dialogue)")
      ->capture_default_str();
  // NDH (CVDN's Navigation from Dialog History): human NDH instances, NDH's supervision, optionally mixed
  // with scripted games; never a val_unseen or test house.
  std::string task_name = "game", supervision_name;
  std::vector<std::string> mix_files;
  double mix_weight = 0;
  navigator->add_option("--task", task_name,
                        "game | ndh: --episodes are NDH instances, each from its start_pano with its human dialogue "
                        "under --history, the teacher walking to --supervision")
      ->capture_default_str();
  navigator->add_option("--supervision", supervision_name,
                        "--task ndh: the teacher's goal, planner_path | player_path | trusted_path (the player's path "
                        "when it passes planner_path's end, else the planner's: the CVDN paper's mixed) | end_panos "
                        "(the goal room); default trusted_path");
  navigator->add_option("--mix-episodes", mix_files, "--task ndh: scripted games (CVDN files) trained on beside them");
  navigator->add_option("--mix-weight", mix_weight,
                        "--task ndh: the weight of --mix-episodes' loss in each batch, the NDH instances' 1 - it "
                        "(0..1; 0: the NDH instances alone)")
      ->capture_default_str();
  auto* speaker = app.add_subcommand("speaker", "cross-entropy on the dialogues' questions and answers");
  spk.Add(speaker);
  struct {
    std::string file;
    int every = 500, limit = 300;
  } speaker_val;
  speaker->add_option("--val", speaker_val.file, "games whose exchanges score the speaker during training (identical states)");
  speaker->add_option("--val-every", speaker_val.every, "iterations between those scores (a multiple of --log-every)")
      ->capture_default_str();
  speaker->add_option("--val-limit", speaker_val.limit, "their first N exchanges (0: all)")->capture_default_str();
  std::string answer_views_name;
  speaker->add_option("--answer-views", answer_views_name,
                      "what an answer is conditioned on: navigator+path (the navigator's own view, then the planner "
                      "path) | relative (the same, headings relative to the navigator's) | path (the path only, as "
                      "older checkpoints); default navigator+path, or --init's");
  std::string bleu_data, bleu_speaker, bleu_features, bleu_pairs;
  std::vector<std::string> bleu_files;
  auto* bleu = app.add_subcommand("bleu", "BLEU-4 of a speaker's greedy questions and answers against episodes' dialogue");
  bleu->add_option("--data", bleu_data, "data root")->required();
  bleu->add_option("--speaker", bleu_speaker, "speaker checkpoint folder")->required();
  bleu->add_option("--episodes", bleu_files, "CVDN or NDH files whose exchanges to speak")->required();
  bleu->add_option("--features", bleu_features, "precomputed-feature TSV (default: semantic features)");
  bleu->add_option("--pairs", bleu_pairs, "write each utterance and its reference here (JSON lines)");
  RmmFlags rf;
  int max_actions = 0, ask_every = 0, rollouts = 0;
  auto* rmm = app.add_subcommand("rmm", "RMM: self-play with branch rollouts, A2C + CE for the navigator, CE + policy "
                                        "gradient for the speaker (from pretrained checkpoints)");
  AddSelfPlayFlags(rmm, rf);
  rmm->add_option("--out", rf.out, "checkpoint folder: the navigator, the speaker in OUT/speaker")->required();
  rmm->add_option("--branches", rf.branches, "N: questions, answers each and rollouts each at every question")
      ->capture_default_str();
  rmm->add_option("--speaker-episodes", rf.speaker_files, "the speaker's cross-entropy dialogues (default --episodes)");
  rmm->add_option("--val", rf.val_file, "validation games (default DATA/cvdn/val_seen.json; never val_unseen or test)");
  rmm->add_option("--iterations", rf.options.iterations)->capture_default_str();
  rmm->add_option("--checkpoint-every", rf.options.checkpoint_every)->capture_default_str();
  rmm->add_option("--val-every", rf.options.val_every, "validation (GP and the speaker's language) every K iterations (0: never)")->capture_default_str();
  rmm->add_option("--val-games", rf.options.val_games, "validation games played (0: all)")->capture_default_str();
  rmm->add_option("--speaker-lr", rf.options.speaker_lr, "speaker learning rate (RMSprop)")->capture_default_str();
  rmm->add_option("--ce-weight", rf.options.weights.ce)->capture_default_str();
  rmm->add_option("--actor-weight", rf.options.weights.actor)->capture_default_str();
  rmm->add_option("--critic-weight", rf.options.weights.critic)->capture_default_str();
  rmm->add_option("--td-steps", rf.options.td_steps, "k of the k-step advantage (1: one step, 0: to the game's end)")
      ->capture_default_str();
  rmm->add_option("--critic-warmup", rf.options.critic_warmup, "iterations that train the critic before the actor term")
      ->capture_default_str();
  rmm->add_option("--speaker-ce-weight", rf.options.weights.speaker_ce)->capture_default_str();
  rmm->add_option("--speaker-pg-weight", rf.options.weights.speaker_pg)->capture_default_str();
  rmm->add_option("--speaker-kl-weight", rf.options.weights.speaker_kl,
                  "KL(speaker || pretrained speaker) a word of the games' generated dialogue (0: none)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  rmm->add_option("--human-val", rf.human_val_file, "held-out human dialogues whose BLEU every validation logs "
                  "(e.g. ndh/val_seen_heldout.json of navchat world script)");
  rmm->add_flag("--no-speaker", rf.no_speaker, "keep the speaker fixed (navigator only)");
  rmm->add_option("--max-actions", max_actions, "actions a game (0: the engine's 80)");
  rmm->add_option("--ask-every", ask_every, "actions between questions (0: the engine's 4)");
  rmm->add_option("--rollouts", rollouts, "action rollouts a question-answer pair (0: N)");
  rmm->add_option("--batch-workers", rf.options.batch_workers, "threads of the navigator's batcher (0: one a core, at most 4)")->capture_default_str();
  rmm->add_option("--speaker-max-batch", rf.options.speaker_max_batch,
                  "rows a batched step of the speakers' words holds (<= 1: none)")->capture_default_str();
  rmm->add_option("--max-batch", rf.options.max_batch, "rows a batched decoder step or encoding holds (<= 1: none)")
      ->capture_default_str();
  rmm->add_option("--sim", rf.sim, "play on a running navchat-sim (host:port) instead of in-process; it must hold "
                                   "the --data files' games");
  rmm->add_option("--sim-tokens", rf.sim_tokens, "its navigator, guide and evaluator credentials (navchat up's tokens.json)");
  rmm->add_option("--guide-name", rf.guide_name, "the guide credential's name, which sessions name")->capture_default_str();
  rmm->add_option("--master-addr", rf.master_addr, "data-parallel: the rendezvous host (default $MASTER_ADDR, 127.0.0.1)");
  rmm->add_option("--master-port", rf.master_port, "data-parallel: its port (default $MASTER_PORT, 29500)");
  rmm->add_option("--rank", rf.rank, "data-parallel: this process's rank (default $RANK, 0)");
  rmm->add_option("--world-size", rf.world_size, "data-parallel: how many ranks (default $WORLD_SIZE, 1)");
  rmm->add_option("--rendezvous-timeout", rf.rendezvous_timeout, "data-parallel: seconds to wait for the store and the "
                  "other ranks")->capture_default_str();
  RmmFlags df;
  DaFlags da_flags;
  auto* da = app.add_subcommand("da", "the data-augmentation baseline: games with the speaker's dialogue, the best of "
                                      "--rollouts by goal progress, one epoch of lambda*generated + (1-lambda)*original");
  AddSelfPlayFlags(da, df);
  da->add_option("--out", df.out, "the navigator checkpoint (generated examples in OUT.games.jsonl)")->required();
  da->add_option("--rollouts", da_flags.rollouts, "rollouts a question (one argmax, the rest sampled)")->capture_default_str();
  da->add_option("--lambda", da_flags.lambda, "weight of the generated examples' loss")->capture_default_str();
  da->add_option("--games", da_flags.games, "the first K training games (0: all)")->capture_default_str();
  da->add_option("--log-every", da_flags.log_every)->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (navchat::rpc::CheckFlagsOnly("navchat-train")) return 0;
  std::cerr << "navchat-train: BLAS: " << agents::BlasDescription() << '\n';
  if (*rmm) {
    rf.options.game.set_max_actions(max_actions);
    rf.options.game.set_ask_every(ask_every);
    rf.options.game.set_rollouts(rollouts);
    return RunRmm(rf);
  }
  if (*da) return RunDa(df, da_flags);
  if (*bleu) return RunBleu(bleu_data, bleu_speaker, bleu_files, bleu_features, bleu_pairs);
  Common& c = *navigator ? nav : spk;

  absl::StatusOr<std::shared_ptr<const sim::World>> world =
      sim::LoadWorld({.connectivity_dir = c.data + "/matterport/connectivity", .annotations_dir = c.data + "/cvdn"});
  if (!world.ok()) return Fail(world.status());
  if (c.episode_files.empty()) c.episode_files.push_back(c.data + "/cvdn/train.json");
  std::vector<sim::Episode> episodes, vocab_episodes;
  for (const std::string& f : c.episode_files) {
    absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f, **world);
    if (!eps.ok()) return Fail(eps.status());
    episodes.insert(episodes.end(), eps->begin(), eps->end());
  }
  vocab_episodes = episodes;
  for (const std::string& f : c.vocab_files) {
    absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f, **world);
    if (!eps.ok()) return Fail(eps.status());
    vocab_episodes.insert(vocab_episodes.end(), eps->begin(), eps->end());
  }
  const std::string kind = *navigator ? "navigator" : "speaker";
  if (!c.init.empty()) {
    absl::StatusOr<agents::Manifest> init = agents::ReadManifest(c.init);
    if (!init.ok()) return Fail(init.status());
    if (init->kind != kind) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--init ", c.init, ": a ", init->kind, " checkpoint, not a ", kind)));
    }
    if (c.vocab_path.empty()) c.vocab_path = c.init + "/vocab.txt";
    if (c.hidden == 0) {
      c.hidden = init->sizes.hidden;
    } else if (c.hidden != init->sizes.hidden) {
      return Fail(absl::InvalidArgumentError(
          absl::StrCat("--hidden ", c.hidden, ": --init ", c.init, " has hidden size ", init->sizes.hidden)));
    }
    if (*navigator && target_cue && !init->sizes.target_cue) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--target-cue: --init ", c.init, " was trained without it")));
    }
    cue_from_init = !target_cue && init->sizes.target_cue;
    target_cue = init->sizes.target_cue;
    // A fine-tune keeps what its starting point was trained to see (checked against the features below).
    absl::StatusOr<agents::AnswerViews> init_views = agents::CheckpointAnswerViews(c.init, *init, nullptr);
    if (!init_views.ok()) return Fail(init_views.status());
    const std::string init_name = agents::AnswerViewsName(*init_views);
    if (answer_views_name.empty()) {
      answer_views_name = init_name;
    } else if (*speaker && answer_views_name != init_name) {
      return Fail(absl::InvalidArgumentError(
          absl::StrCat("--answer-views ", answer_views_name, ": --init ", c.init, " was trained with ", init_name)));
    }
  }
  absl::StatusOr<std::unique_ptr<sim::FeatureStore>> loaded = Features(*world, c.features_tsv);
  if (!loaded.ok()) return Fail(loaded.status());
  std::unique_ptr<sim::FeatureStore> features = *std::move(loaded);
  absl::StatusOr<agents::Vocab> vocab = [&]() -> absl::StatusOr<agents::Vocab> {
    if (!c.vocab_path.empty()) return agents::Vocab::Load(c.vocab_path);
    return agents::BuildVocab(vocab_episodes, c.min_count);
  }();
  if (!vocab.ok()) return Fail(vocab.status());
  agents::ModelSizes sizes;
  sizes.vocab = vocab->size();
  sizes.feature = features->dim();
  if (c.hidden != 0) sizes.hidden = c.hidden;
  sizes.target_cue = *navigator && target_cue;
  if (absl::Status st = agents::CheckTargetCue(sizes, *features); !st.ok()) {
    return Fail(absl::InvalidArgumentError(
        absl::StrCat(cue_from_init ? absl::StrCat("--init ", c.init, " (trained with the target cue)") : "--target-cue", ": ",
                     st.message())));
  }
  c.options.data_description = absl::StrCat(c.data, ": ", absl::StrJoin(c.episode_files, ", "));
  c.options.init = c.init;
  // Fine-tuning starts from --init's weights (a --resume of this run's own checkpoint then overrides them).
  auto start_from_init = [&](torch::nn::Module& model) -> absl::Status {
    return c.init.empty() ? absl::OkStatus() : agents::LoadWeights(c.init, model);
  };
  auto log = [](const agents::TrainLog& l) {
    std::cout << nlohmann::json{{"iteration", l.iteration}, {"loss", l.loss}, {"examples_per_s", l.examples_per_second}}.dump()
              << std::endl;
  };
  absl::StatusOr<double> loss;
  // The initial weights from --seed too: LibTorch seeds its default generator at random in each process.
  torch::manual_seed(c.options.seed);
  if (*navigator && (task_name != "game" || !supervision_name.empty() || !mix_files.empty() || mix_weight != 0)) {
    // NDH: every training episode an NDH instance, none in a held-out house, the scripted mix's too.
    if (task_name != "ndh") {
      return Fail(absl::InvalidArgumentError(task_name != "game"
                                                 ? absl::StrCat("--task '", task_name, "': expected game or ndh")
                                                 : "--supervision, --mix-episodes and --mix-weight go with --task ndh"));
    }
    if (supervision_name.empty()) supervision_name = "trusted_path";
    absl::StatusOr<sim::GoalKind> goal = sim::ParseGoalKind(supervision_name);
    if (!goal.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--supervision: ", goal.status().message())));
    if (mix_weight < 0 || mix_weight > 1) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--mix-weight ", mix_weight, ": expected 0..1")));
    }
    if ((mix_weight > 0) != !mix_files.empty()) {
      return Fail(absl::InvalidArgumentError("--mix-episodes and --mix-weight (> 0) go together"));
    }
    absl::StatusOr<absl::flat_hash_map<std::string, std::string>> held_out = HeldOutHouses(c.data);
    if (!held_out.ok()) return Fail(held_out.status());
    if (held_out->empty()) {
      std::cerr << "navchat-train: " << c.data << "/matterport/splits.json: none; no house is held out\n";
    }
    for (const std::string& f : c.episode_files) {
      absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f, **world);  // again, per file, to name it
      if (!eps.ok()) return Fail(eps.status());
      for (size_t i = 0; i < eps->size(); ++i) {
        if ((*eps)[i].view.kind != sim::EpisodeKind::kNdh) {
          return Fail(absl::InvalidArgumentError(absl::StrCat(
              f, ": [", i, "] (", (*eps)[i].view.id, "): not an NDH instance (inst_idx, start_pano, dialog_history)")));
        }
      }
      if (absl::Status st = CheckTrainingHouses(f, *eps, *held_out, c.data); !st.ok()) return Fail(st);
    }
    std::vector<sim::Episode> mix;
    for (const std::string& f : mix_files) {
      absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(f, **world);
      if (!eps.ok()) return Fail(eps.status());
      if (absl::Status st = CheckTrainingHouses(f, *eps, *held_out, c.data); !st.ok()) return Fail(st);
      mix.insert(mix.end(), eps->begin(), eps->end());
    }
    absl::StatusOr<History> history = agents::ParseHistory(history_name);
    if (!history.ok()) return Fail(history.status());
    absl::StatusOr<agents::Feedback> feedback = agents::ParseFeedback(feedback_name);
    if (!feedback.ok()) return Fail(feedback.status());
    c.options.feedback = *feedback;
    // Each NDH instance is one exchange, from where its question was asked (what a navigator trained per
    // exchange does at a game's exchanges too: agents/registry.cc's `afresh`).
    c.options.examples = "exchange";
    absl::StrAppend(&c.options.data_description, "; task ndh, supervision ", supervision_name);
    if (!mix.empty()) {
      absl::StrAppend(&c.options.data_description, "; mixed with ", absl::StrJoin(mix_files, ", "), " at weight ", mix_weight);
    }
    const std::vector<agents::NavExample> human =
        agents::NavigatorExamples(episodes, **world, *vocab, *history, agents::ExampleStarts::kExchange, *goal);
    const std::vector<agents::NavExample> scripted =
        agents::NavigatorExamples(mix, **world, *vocab, *history, agents::ExampleStarts::kExchange);
    std::cerr << "navchat-train: " << human.size() << " NDH examples (supervision " << supervision_name << ") from "
              << episodes.size() << " instances";
    if (!mix.empty()) std::cerr << ", " << scripted.size() << " scripted at weight " << mix_weight;
    std::cerr << "\n";
    agents::Navigator model(sizes);
    if (absl::Status st = start_from_init(*model); !st.ok()) return Fail(st);
    loss = mix.empty() ? agents::TrainNavigator(model, *vocab, *features, human, c.options, *history, log)
                       : agents::TrainNavigatorMixed(model, *vocab, *features, scripted, human, mix_weight, c.options,
                                                     *history, log);
  } else if (*navigator) {
    absl::StatusOr<History> history = agents::ParseHistory(history_name);
    if (!history.ok()) return Fail(history.status());
    absl::StatusOr<agents::Feedback> feedback = agents::ParseFeedback(feedback_name);
    if (!feedback.ok()) return Fail(feedback.status());
    c.options.feedback = *feedback;
    absl::StatusOr<agents::ExampleStarts> starts = agents::ParseExampleStarts(examples_name);
    if (!starts.ok()) return Fail(starts.status());
    c.options.examples = examples_name;
    const std::vector<agents::NavExample> examples =
        agents::NavigatorExamples(episodes, **world, *vocab, *history, *starts);
    std::cerr << "navchat-train: " << examples.size() << " navigator examples from " << episodes.size() << " episodes\n";
    agents::Navigator model(sizes);
    if (absl::Status st = start_from_init(*model); !st.ok()) return Fail(st);
    loss = agents::TrainNavigator(model, *vocab, *features, examples, c.options, *history, log);
  } else {
    absl::StatusOr<agents::AnswerViews> views =
        agents::ParseAnswerViews(answer_views_name.empty() ? "navigator+path" : answer_views_name);
    if (!views.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--answer-views: ", views.status().message())));
    if (absl::Status st = agents::CheckAnswerViews(*views, *features); !st.ok()) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--answer-views: ", st.message())));
    }
    c.options.answer_views = agents::AnswerViewsName(*views);
    absl::StatusOr<std::vector<agents::SpeakerExample>> examples =
        agents::SpeakerExamples(episodes, **world, *features, *vocab, *views);
    if (!examples.ok()) return Fail(examples.status());
    agents::Speaker model(sizes);
    if (absl::Status st = start_from_init(*model); !st.ok()) return Fail(st);
    // --val: the speaker at the states of those games' exchanges (scripted games: the scripted speakers'
    // own), scored every --val-every iterations into the log line, so a run shows when it learns and stops.
    std::vector<agents::SpeakerExample> val;
    if (!speaker_val.file.empty()) {
      if (speaker_val.every < 1 || speaker_val.every % c.options.log_every != 0) {
        return Fail(absl::InvalidArgumentError(absl::StrCat("--val-every ", speaker_val.every,
                                                            ": a positive multiple of --log-every ", c.options.log_every)));
      }
      absl::StatusOr<std::vector<sim::Episode>> eps = sim::LoadEpisodes(speaker_val.file, **world);
      if (!eps.ok()) return Fail(eps.status());
      absl::StatusOr<std::vector<agents::SpeakerExample>> v = agents::SpeakerExamples(*eps, **world, *features, *vocab, *views);
      if (!v.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--val ", speaker_val.file, ": ", v.status().message())));
      val = *std::move(v);
      if (speaker_val.limit > 0 && static_cast<int>(val.size()) > 2 * speaker_val.limit) val.resize(2 * speaker_val.limit);
    }
    const absl::flat_hash_set<std::string> rooms = RoomWords(**world);
    auto speaker_log = [&](const agents::TrainLog& l) {
      nlohmann::json line = {{"iteration", l.iteration}, {"loss", l.loss}, {"examples_per_s", l.examples_per_second}};
      if (!val.empty() && l.iteration % speaker_val.every == 0) {
        line["val"] = BleuJson(agents::SpeakerBleu(model, *vocab, val, 40, rooms));  // leaves the model in eval mode;
      }                                                                                 // the loop sets train() again
      std::cout << line.dump() << std::endl;
    };
    loss = agents::TrainSpeaker(model, *vocab, *examples, c.options, features->kind(), speaker_log);
  }
  if (!loss.ok()) return Fail(loss.status());
  std::cout << nlohmann::json{{"done", c.options.out}, {"loss", *loss}}.dump() << std::endl;
  return 0;
}
