// Both agent servers on loopback against a real simulator server: ask, answer, roll out (the state blob
// continues a rollout exactly, and forks), and bad input refused with clear codes.
#include <cmath>
#include <cstring>
#include <filesystem>
#include <future>

#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "agents/service/agent_service.h"
#include "agents/step_batcher.h"
#include "agents/training.h"
#include "sim_client/sim_client.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "rpc/serve.h"
#include "server/simulator_service.h"
#include "simulator/house_gen.h"

namespace navchat::agents {
namespace {

using ::testing::HasSubstr;

constexpr char kNav[] = "nav-token", kNav2[] = "nav2-token", kGuide[] = "guide-token", kAdmin[] = "admin-token";

class AgentServersTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    gen_ = new sim::GeneratedWorld(sim::GenerateWorld({.houses = 3, .seed = 5}).value());
    world_ = new std::shared_ptr<const sim::World>(sim::LoadWorldFromFiles(gen_->files).value());
    episodes_ = new std::vector<sim::Episode>(sim::GeneratedEpisodes(*gen_, **world_).value());
    features_ = new std::shared_ptr<const sim::FeatureStore>(sim::FeatureStore::Semantic(*world_));
    dir_ = new std::string(std::filesystem::temp_directory_path() / absl::StrCat("navchat-agent-servers-", ::getpid()));
    const Vocab vocab = BuildVocab(*episodes_, 1);
    ModelSizes sizes;
    sizes.vocab = vocab.size();
    sizes.feature = (*features_)->dim();
    torch::manual_seed(3);
    Navigator nav(sizes);
    {
      // Untrained, and it never stops: a rollout runs the actions it is asked for whatever the random
      // weights (and so the vocabulary's size) make of the first steps.
      torch::NoGradGuard no_grad;
      nav->decoder_out->bias[kNavActions - 1].fill_(-1e4);
    }
    ASSERT_TRUE(SaveCheckpoint(*dir_ + "/nav", *nav, nullptr, vocab, {"navigator", sizes, "semantic", "all", "", 3, 0, ""}).ok());
  }
  static void TearDownTestSuite() { std::filesystem::remove_all(*dir_); }

  void SetUp() override {
    auto auth = server::Authenticator::FromSpecs({absl::StrCat("navigator:nav1:", kNav), absl::StrCat("navigator:nav2:", kNav2),
                                                  absl::StrCat("guide:guide1:", kGuide), absl::StrCat("admin:root:", kAdmin)});
    ASSERT_TRUE(auth.ok());
    auto core = std::make_unique<server::SimulatorCore>(*world_, std::vector<server::SplitEpisodes>{{"all", *episodes_}},
                                                        server::CoreOptions{});
    auto sim = server::Server::BuildAndStart({}, std::move(core), *std::move(auth), server::TokenSigner::Random());
    ASSERT_TRUE(sim.ok()) << sim.status();
    sim_ = *std::move(sim);
    sim_address_ = absl::StrCat("127.0.0.1:", sim_->port());
    channel_ = grpc::CreateChannel(sim_address_, grpc::InsecureChannelCredentials());
  }

  // A navigator server with `policy` (learned: the untrained checkpoint), and a scripted guide server.
  void Serve(const std::string& policy, int max_batch = 0) {
    const std::string spec = policy == "learned" ? "learned:" + *dir_ + "/nav" : policy;
    auto nav = MakeNavigator(spec, *features_, 1, max_batch);
    ASSERT_TRUE(nav.ok()) << nav.status();
    navigator_ = std::make_unique<service::NavigatorService>(*world_, *std::move(nav), MakeSpeaker("scripted", *features_).value(),
                                                    channel_, service::NavigatorService::Options{spec, "scripted", kAdmin, {}});
    guide_ = std::make_unique<service::GuideService>(*world_, MakeSpeaker("scripted", *features_).value(), channel_,
                                            service::GuideService::Options{"scripted", kGuide, {}});
    rpc::ListenOptions listen;
    listen.max_message_bytes = 64 << 10;
    auto server = rpc::StartGrpcServer(listen, {navigator_.get(), guide_.get()}, &port_);
    ASSERT_TRUE(server.ok()) << server.status();
    agents_ = *std::move(server);
    auto ch = grpc::CreateChannel(absl::StrCat("127.0.0.1:", port_), grpc::InsecureChannelCredentials());
    nav_stub_ = v1::Navigator::NewStub(ch);
    guide_stub_ = v1::Guide::NewStub(ch);
  }
  void TearDown() override {
    if (agents_) agents_->Shutdown();
  }

  std::string Start(int episode = 0, const char* token = kNav) {
    auto obs = sim_client::SimClient::Connect(sim_address_, token).Start((*episodes_)[episode].view.id, "guide1");
    EXPECT_TRUE(obs.ok()) << obs.status();
    return obs.ok() ? obs->session_id() : "";
  }
  static std::unique_ptr<grpc::ClientContext> As(const char* token) {
    auto c = std::make_unique<grpc::ClientContext>();
    if (token != nullptr) c->AddMetadata("authorization", absl::StrCat("Bearer ", token));
    return c;
  }
  grpc::Status Rollout(const std::string& session, int k, const std::string& state, v1::RolloutResponse* out,
                       const char* token = kNav) {
    v1::RolloutRequest req;
    req.set_session_id(session);
    req.set_target((*episodes_)[0].view.target);
    req.set_max_actions(k);
    req.set_state(state);
    return nav_stub_->Rollout(As(token).get(), req, out);
  }
  grpc::Status Answer(const std::string& session, const std::string& question, v1::AnswerResponse* out,
                      const char* token = kNav, int n = 1) {
    v1::AnswerRequest req;
    req.set_session_id(session);
    req.set_target("plant");
    req.set_question(question);
    req.set_n(n);
    return guide_stub_->Answer(As(token).get(), req, out);
  }

  static sim::GeneratedWorld* gen_;
  static std::shared_ptr<const sim::World>* world_;
  static std::vector<sim::Episode>* episodes_;
  static std::shared_ptr<const sim::FeatureStore>* features_;
  static std::string* dir_;
  std::unique_ptr<server::Server> sim_;
  std::string sim_address_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<service::NavigatorService> navigator_;
  std::unique_ptr<service::GuideService> guide_;
  std::unique_ptr<grpc::Server> agents_;
  int port_ = 0;
  std::unique_ptr<v1::Navigator::Stub> nav_stub_;
  std::unique_ptr<v1::Guide::Stub> guide_stub_;
};
sim::GeneratedWorld* AgentServersTest::gen_;
std::shared_ptr<const sim::World>* AgentServersTest::world_;
std::vector<sim::Episode>* AgentServersTest::episodes_;
std::shared_ptr<const sim::FeatureStore>* AgentServersTest::features_;
std::string* AgentServersTest::dir_;

TEST_F(AgentServersTest, TheTeacherRollsOutToTheGoalRoomInPieces) {
  Serve("teacher");
  const std::string session = Start();
  std::string state;
  v1::RolloutResponse out;
  int actions = 0;
  for (int call = 0; call < 40 && !out.stopped(); ++call) {
    out.Clear();
    ASSERT_TRUE(Rollout(session, 4, state, &out).ok());
    EXPECT_EQ(out.actions_size(), out.log_probs_size());
    EXPECT_EQ(out.actions_size(), out.observations_size());
    actions += out.actions_size();
    state = out.state();
  }
  ASSERT_TRUE(out.stopped());
  auto score = sim_client::SimClient::Connect(sim_address_, kAdmin).Score(session);
  ASSERT_TRUE(score.ok());
  EXPECT_TRUE(score->success()) << "nav error " << score->nav_error() << " after " << actions << " actions";
}

TEST_F(AgentServersTest, TheStateBlobContinuesARolloutExactlyAndForks) {
  Serve("learned");
  const std::string whole = Start(), pieces = Start();
  v1::RolloutResponse all, first, second;
  ASSERT_TRUE(Rollout(whole, 8, "", &all).ok());
  ASSERT_TRUE(Rollout(pieces, 3, "", &first).ok());
  ASSERT_TRUE(Rollout(pieces, 5, first.state(), &second).ok());
  std::vector<int> split_actions(first.actions().begin(), first.actions().end());
  split_actions.insert(split_actions.end(), second.actions().begin(), second.actions().end());
  const std::vector<int> whole_actions(all.actions().begin(), all.actions().end());
  EXPECT_EQ(std::vector<int>(split_actions.begin(), split_actions.begin() + whole_actions.size()), whole_actions);
  for (int k = 0; k < std::min(first.log_probs_size(), all.log_probs_size()); ++k) {
    EXPECT_NEAR(first.log_probs(k), all.log_probs(k), 1e-5);
    EXPECT_LE(all.log_probs(k), 0);
  }
  // A branch: fork the session, copy the blob; both continue the same way.
  auto forks = sim_client::SimClient::Connect(sim_address_, kNav).Fork(pieces, 2);
  ASSERT_TRUE(forks.ok());
  v1::RolloutResponse a, b;
  ASSERT_TRUE(Rollout((*forks)[0].session_id(), 4, first.state(), &a).ok());
  ASSERT_TRUE(Rollout((*forks)[1].session_id(), 4, first.state(), &b).ok());
  EXPECT_EQ(std::vector<int>(a.actions().begin(), a.actions().end()), std::vector<int>(b.actions().begin(), b.actions().end()));
}

TEST_F(AgentServersTest, ConcurrentRolloutsShareBatchesAndMatchUnbatchedOnes) {
  Serve("learned", 32);
  std::vector<std::string> sessions;
  for (int i = 0; i < 8; ++i) sessions.push_back(Start(i % static_cast<int>(episodes_->size())));
  std::vector<std::future<v1::RolloutResponse>> calls;
  for (const std::string& s : sessions) {
    calls.push_back(std::async(std::launch::async, [&, s] {
      v1::RolloutResponse out;
      EXPECT_TRUE(Rollout(s, 10, "", &out).ok());
      return out;
    }));
  }
  std::vector<v1::RolloutResponse> batched;
  for (auto& c : calls) batched.push_back(c.get());
  // The same sessions' episodes again, one at a time on an unbatched server.
  agents_->Shutdown();
  Serve("learned", 0);
  for (size_t i = 0; i < sessions.size(); ++i) {
    v1::RolloutResponse one;
    ASSERT_TRUE(Rollout(Start(static_cast<int>(i) % static_cast<int>(episodes_->size())), 10, "", &one).ok());
    EXPECT_EQ(std::vector<int>(one.actions().begin(), one.actions().end()),
              std::vector<int>(batched[i].actions().begin(), batched[i].actions().end()));
  }
}

// Issue #28: an RMM step's rollouts in one RolloutBatch call give what each gives as its own Rollout
// (the batched steps round in the last bits only), in order; bad items are refused by index.
TEST_F(AgentServersTest, ARolloutBatchGivesWhatItsRolloutsGiveOneByOne) {
  Serve("learned", 32);
  const std::string root = Start();
  auto sim = sim_client::SimClient::Connect(sim_address_, kNav);
  auto forks = sim.Fork(root, 12);
  ASSERT_TRUE(forks.ok()) << forks.status();
  const std::vector<std::pair<std::string, std::string>> pairs = {
      {"where now?", "go up the stairs"}, {"which way?", "turn left at the table"}, {"here?", "the room ahead"}};
  auto request = [&](int i, const std::string& session) {
    v1::RolloutRequest req;
    req.set_session_id(session);
    req.set_target((*episodes_)[0].view.target);
    req.set_history(v1::HISTORY_ALL);
    for (const std::string& text : {pairs[i % 3].first, pairs[i % 3].second}) {
      v1::DialogTurn* t = req.add_dialogue();
      t->set_speaker(req.dialogue_size() == 1 ? "navigator" : "guide");
      t->set_message(text);
    }
    req.set_max_actions(3 + i % 4);
    req.set_sample(i >= 3);
    req.set_seed(100 + i);
    req.set_keep_state_after(i % 2 == 0 ? 2 : 0);
    return req;
  };
  v1::RolloutBatchRequest batch;
  for (int i = 0; i < 6; ++i) *batch.add_rollouts() = request(i, (*forks)[i].session_id());
  v1::RolloutBatchResponse together;
  grpc::Status st = nav_stub_->RolloutBatch(As(kNav).get(), batch, &together);
  ASSERT_TRUE(st.ok()) << st.error_message();
  ASSERT_EQ(together.results_size(), 6);
  for (int i = 0; i < 6; ++i) {
    v1::RolloutResponse alone;
    v1::RolloutRequest req = request(i, (*forks)[6 + i].session_id());
    ASSERT_TRUE(nav_stub_->Rollout(As(kNav).get(), req, &alone).ok());
    const v1::RolloutResponse& b = together.results(i);
    EXPECT_EQ(std::vector<int>(b.actions().begin(), b.actions().end()),
              std::vector<int>(alone.actions().begin(), alone.actions().end())) << "rollout " << i;
    EXPECT_EQ(b.actions_size(), req.max_actions()) << "this navigator never stops";
    ASSERT_EQ(b.log_probs_size(), alone.log_probs_size());
    for (int k = 0; k < b.log_probs_size(); ++k) EXPECT_NEAR(b.log_probs(k), alone.log_probs(k), 1e-4);
    ASSERT_EQ(b.observations_size(), alone.observations_size());
    for (int k = 0; k < b.observations_size(); ++k) {
      EXPECT_EQ(b.observations(k).viewpoint(), alone.observations(k).viewpoint());
      EXPECT_EQ(b.observations(k).view_index(), alone.observations(k).view_index());
      EXPECT_EQ(b.observations(k).session_id(), batch.rollouts(i).session_id());
    }
    // The state blobs: "NVS2", hidden size, previous action, turns, then h and c as float32.
    for (const auto& [x, y] : {std::pair{b.state(), alone.state()}, std::pair{b.kept_state(), alone.kept_state()}}) {
      ASSERT_EQ(x.size(), y.size());
      if (x.empty()) continue;
      EXPECT_EQ(x.substr(0, 28), y.substr(0, 28)) << "rollout " << i;
      std::vector<float> fx((x.size() - 28) / 4), fy(fx.size());
      std::memcpy(fx.data(), x.data() + 28, fx.size() * 4);
      std::memcpy(fy.data(), y.data() + 28, fy.size() * 4);
      for (size_t k = 0; k < fx.size(); ++k) ASSERT_NEAR(fx[k], fy[k], 1e-4) << "rollout " << i << " float " << k;
    }
    EXPECT_EQ(b.kept_state().empty(), i % 2 != 0) << "kept after 2 actions when asked";
    // Only the last observation's signed state comes back (the one the caller reads).
    for (int k = 0; k + 1 < b.observations_size(); ++k) EXPECT_TRUE(b.observations(k).state().empty());
    EXPECT_FALSE(b.observations().rbegin()->state().empty());
  }
  // Each fork moved as its rollout says: the simulator saw the batch's actions.
  auto after = sim.Observe((*forks)[5].session_id());
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->viewpoint(), together.results(5).observations().rbegin()->viewpoint());

  v1::RolloutBatchRequest bad;
  v1::RolloutBatchResponse out;
  st = nav_stub_->RolloutBatch(As(kNav).get(), bad, &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("RolloutBatch: rollouts: none"));
  for (int i = 0; i < 65; ++i) *bad.add_rollouts() = request(0, root);
  st = nav_stub_->RolloutBatch(As(kNav).get(), bad, &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_THAT(st.error_message(), HasSubstr("65 items, at most 64"));
  bad.mutable_rollouts()->DeleteSubrange(3, 62);
  for (int i = 0; i < 3; ++i) bad.mutable_rollouts(i)->set_session_id((*forks)[i].session_id());
  bad.mutable_rollouts(2)->set_max_actions(0);
  st = nav_stub_->RolloutBatch(As(kNav).get(), bad, &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("RolloutBatch: rollouts[2]: max_actions = 0"));
  bad.mutable_rollouts(2)->set_max_actions(2);
  bad.mutable_rollouts(1)->set_session_id("no-such-session");
  st = nav_stub_->RolloutBatch(As(kNav).get(), bad, &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND) << st.error_message();
  EXPECT_THAT(st.error_message(), HasSubstr("rollouts[1]: simulator"));
  bad.mutable_rollouts(1)->set_session_id((*forks)[0].session_id());  // rollouts[0]'s too
  st = nav_stub_->RolloutBatch(As(kNav).get(), bad, &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << st.error_message();
  EXPECT_THAT(st.error_message(),
              HasSubstr("RolloutBatch: rollouts[1]: session " + (*forks)[0].session_id() + " is also rollouts[0]'s"));
  bad.mutable_rollouts(1)->set_session_id((*forks)[1].session_id());
  st = nav_stub_->RolloutBatch(As(nullptr).get(), bad, &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  st = nav_stub_->RolloutBatch(As(kNav2).get(), bad, &out);  // another navigator's sessions
  EXPECT_EQ(st.error_code(), grpc::StatusCode::PERMISSION_DENIED) << st.error_message();
}

TEST_F(AgentServersTest, AskAndAnswerGiveNUtterances) {
  Serve("teacher");
  const std::string session = Start();
  v1::AskRequest ask;
  ask.set_session_id(session);
  ask.set_target("plant");
  ask.set_n(3);
  v1::AskResponse questions;
  ASSERT_TRUE(nav_stub_->Ask(As(kNav).get(), ask, &questions).ok());
  ASSERT_EQ(questions.questions_size(), 3);
  for (const v1::Utterance& q : questions.questions()) EXPECT_FALSE(q.text().empty());
  v1::AnswerResponse answers;
  ASSERT_TRUE(Answer(session, questions.questions(0).text(), &answers, kNav, 3).ok());
  ASSERT_EQ(answers.answers_size(), 3);
  EXPECT_FALSE(answers.answers(0).text().empty());
  v1::AgentInfo info;
  ASSERT_TRUE(nav_stub_->Describe(As(nullptr).get(), v1::DescribeRequest(), &info).ok());
  EXPECT_EQ(info.policy(), "teacher");
}

TEST_F(AgentServersTest, BadInputIsRefusedWithClearCodes) {
  Serve("learned");
  const std::string session = Start();
  v1::RolloutResponse out;
  grpc::Status st = Rollout("no-such-session", 3, "", &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND) << st.error_message();
  EXPECT_THAT(st.error_message(), HasSubstr("Rollout: simulator:"));
  st = Rollout(session, 0, "", &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("max_actions"));
  st = Rollout(session, 3, "not a state", &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("state:"));
  st = Rollout(session, 3, "", &out, nullptr);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  st = Rollout(session, 3, "", &out, kNav2);  // another navigator's session
  EXPECT_EQ(st.error_code(), grpc::StatusCode::PERMISSION_DENIED) << st.error_message();

  v1::AnswerResponse answers;
  st = Answer(session, "", &answers);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("question: empty"));
  st = Answer("no-such-session", "where?", &answers);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND);
  st = Answer(session, std::string(5000, 'a'), &answers);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  st = Answer(session, std::string(100 << 10, 'a'), &answers);  // over the server's message limit
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  st = Answer(session, "where?", &answers, kNav2);  // nobody but the session's owner hears its guide
  EXPECT_EQ(st.error_code(), grpc::StatusCode::PERMISSION_DENIED) << st.error_message();
  st = Answer(session, "where?", &answers, kNav, 99);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("n = 99"));
}

// Issue #30: the agent guide is held to the game (the simulator counts its reads), gives at most 3
// answers a call, and neither agent takes a temperature that is not a number.
TEST_F(AgentServersTest, TheGuideIsHeldToTheGameAndBothRefuseANanTemperature) {
  Serve("teacher");
  const std::string session = Start();
  v1::AnswerResponse answers;
  grpc::Status st = Answer(session, "where?", &answers, kNav, 4);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("Answer: n = 4, expected 0..3"));
  v1::AskRequest ask;
  ask.set_session_id(session);
  ask.set_target("plant");
  ask.set_temperature(std::nan(""));
  v1::AskResponse questions;
  st = nav_stub_->Ask(As(kNav).get(), ask, &questions);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("Ask: temperature = nan"));
  v1::AnswerRequest nan;
  nan.set_session_id(session);
  nan.set_target("plant");
  nan.set_question("where?");
  nan.set_temperature(std::nan(""));
  st = guide_stub_->Answer(As(kNav).get(), nan, &answers);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("Answer: temperature = nan"));
  // A session started without rules: 4 reads at one question (RMM's N), the state after each counted.
  for (int k = 0; k < 4; ++k) {
    st = Answer(session, "where?", &answers);
    ASSERT_TRUE(st.ok()) << k << ": " << st.error_message();
    EXPECT_FALSE(answers.session_state().empty());
  }
  st = Answer(session, "where?", &answers);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << st.error_message();
  EXPECT_THAT(st.error_message(), HasSubstr("answers_per_question"));
  // Stopped: no more answers.
  auto nav = sim_client::SimClient::Connect(sim_address_, kNav);
  ASSERT_TRUE(nav.Act(session, v1::ACTION_STOP).ok());
  st = Answer(session, "where?", &answers);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << st.error_message();
  EXPECT_THAT(st.error_message(), HasSubstr("has stopped"));
}

// Concurrent encodings of histories of different lengths share a batch, and each equals the history
// encoded alone (the RMM step's nine dialogues, games played at once).
TEST(StepBatcherTest, ConcurrentEncodingsRunTogetherAndEqualSingleOnes) {
  ModelSizes sizes;
  sizes.vocab = 50;
  sizes.feature = 16;
  torch::manual_seed(5);
  Navigator model(sizes);
  model->eval();
  torch::NoGradGuard no_grad;
  StepBatcher batcher(model, 16, std::chrono::milliseconds(20));
  constexpr int kRows = 6;
  std::vector<torch::Tensor> histories;
  std::vector<NavigatorState> want;
  for (int i = 0; i < kRows; ++i) {
    torch::Tensor h = torch::zeros({1, kHistoryLength}, torch::kInt64);
    const int64_t real = 10 + 25 * i;  // up to 135 of 160
    h.slice(1, 0, real).copy_(torch::randint(1, sizes.vocab, {1, real}, torch::kInt64));
    histories.push_back(h);
    want.push_back(model->Encode(h));
  }
  std::vector<NavigatorState> got(kRows);
  std::vector<std::thread> threads;
  for (int i = 0; i < kRows; ++i) threads.emplace_back([&, i] { got[i] = batcher.Encode(histories[i]); });
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(batcher.rows(), kRows);
  EXPECT_LT(batcher.batches(), kRows) << "no two encodings shared a batch";
  const StepBatcher::Usage usage = batcher.usage();
  EXPECT_EQ(usage.encode_rows, kRows);
  EXPECT_EQ(usage.encode_batches, batcher.batches());
  // Each batch runs its longest history's tokens: at least the longest's 135, at most every batch's 135.
  EXPECT_GE(usage.encode_time_steps, 135);
  EXPECT_LE(usage.encode_time_steps, 135 * usage.encode_batches);
  EXPECT_GT(usage.encode_seconds, 0);
  EXPECT_EQ(usage.step_rows, 0);
  for (int i = 0; i < kRows; ++i) {
    EXPECT_EQ(got[i].ctx.sizes(), want[i].ctx.sizes()) << i;
    EXPECT_TRUE(torch::allclose(got[i].ctx, want[i].ctx, 1e-4, 1e-5)) << i;
    EXPECT_TRUE(torch::allclose(got[i].h, want[i].h, 1e-4, 1e-5)) << i;
    EXPECT_TRUE(torch::allclose(got[i].c, want[i].c, 1e-4, 1e-5)) << i;
    EXPECT_TRUE(torch::equal(got[i].mask, want[i].mask)) << i;
  }
  // A bad row fails its callers, not the process; the batcher goes on.
  EXPECT_THROW(batcher.Encode(torch::full({1, 4}, int64_t{sizes.vocab + 7}, torch::kInt64)), std::runtime_error);
  EXPECT_TRUE(torch::allclose(batcher.Encode(histories[0]).h, want[0].h, 1e-4, 1e-5));
}

// Pieces of histories continued from different encoder states (dialogue prefixes encoded before),
// of different lengths, batched: each equals its own run.
TEST(StepBatcherTest, ConcurrentEncoderRunsFromTheirOwnStatesEqualSingleOnes) {
  ModelSizes sizes;
  sizes.vocab = 50;
  sizes.feature = 16;
  torch::manual_seed(6);
  Navigator model(sizes);
  model->eval();
  torch::NoGradGuard no_grad;
  StepBatcher batcher(model, 16, std::chrono::milliseconds(20));
  constexpr int kRows = 5;
  std::vector<torch::Tensor> ids, h0, c0;
  std::vector<NavigatorImpl::EncoderRun> want;
  for (int i = 0; i < kRows; ++i) {
    const int64_t n = 3 + 11 * i;
    ids.push_back(torch::randint(1, sizes.vocab, {1, n}, torch::kInt64));
    h0.push_back(i == 0 ? torch::Tensor() : 0.5 * torch::randn({1, sizes.hidden}));
    c0.push_back(i == 0 ? torch::Tensor() : torch::randn({1, sizes.hidden}));
    want.push_back(model->RunEncoder(ids[i], torch::full({1}, n, torch::kInt64),
                                     i == 0 ? torch::zeros({1, sizes.hidden}) : h0[i],
                                     i == 0 ? torch::zeros({1, sizes.hidden}) : c0[i]));
  }
  std::vector<NavigatorImpl::EncoderRun> got(kRows);
  std::vector<std::thread> threads;
  for (int i = 0; i < kRows; ++i) threads.emplace_back([&, i] { got[i] = batcher.RunEncoder(ids[i], h0[i], c0[i]); });
  for (std::thread& t : threads) t.join();
  EXPECT_LT(batcher.batches(), kRows) << "no two runs shared a batch";
  for (int i = 0; i < kRows; ++i) {
    EXPECT_EQ(got[i].out.sizes(), want[i].out.sizes()) << i;
    EXPECT_TRUE(torch::allclose(got[i].out, want[i].out, 1e-4, 1e-5)) << i;
    EXPECT_TRUE(torch::allclose(got[i].h, want[i].h, 1e-4, 1e-5)) << i;
    EXPECT_TRUE(torch::allclose(got[i].c, want[i].c, 1e-4, 1e-5)) << i;
  }
  // Two pieces one after the other are the whole.
  const torch::Tensor whole = torch::cat({ids[1], ids[2]}, 1);
  const auto zeros = torch::zeros({1, sizes.hidden});
  const NavigatorImpl::EncoderRun all = model->RunEncoder(whole, torch::full({1}, whole.size(1), torch::kInt64), zeros, zeros);
  const NavigatorImpl::EncoderRun first = batcher.RunEncoder(ids[1], {}, {});
  const NavigatorImpl::EncoderRun second = batcher.RunEncoder(ids[2], first.h, first.c);
  EXPECT_TRUE(torch::allclose(torch::cat({first.out, second.out}, 1), all.out, 1e-4, 1e-5));
  EXPECT_TRUE(torch::allclose(second.h, all.h, 1e-4, 1e-5));
}

TEST(StepBatcherTest, ConcurrentStepsRunTogetherAndEqualSingleSteps) {
  ModelSizes sizes;
  sizes.vocab = 50;
  sizes.feature = 16;
  torch::manual_seed(4);
  Navigator model(sizes);
  model->eval();
  torch::NoGradGuard no_grad;
  StepBatcher batcher(model, 16, std::chrono::milliseconds(20));
  constexpr int kRows = 8;
  std::vector<NavigatorState> states, expected;
  std::vector<torch::Tensor> features, want;
  for (int i = 0; i < kRows; ++i) {
    torch::Tensor history = torch::randint(1, sizes.vocab, {1, kHistoryLength}, torch::kInt64);
    states.push_back(model->Encode(history));
    expected.push_back(states.back());
    features.push_back(torch::randn({1, sizes.feature}));
    want.push_back(model->Step(expected.back(), torch::full({1}, int64_t{kStartAction}), features.back()));
  }
  std::vector<std::thread> threads;
  std::vector<torch::Tensor> got(kRows);
  for (int i = 0; i < kRows; ++i) {
    threads.emplace_back([&, i] { got[i] = batcher.Step(states[i], kStartAction, features[i]); });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(batcher.rows(), kRows);
  EXPECT_LT(batcher.batches(), kRows) << "no two steps shared a batch";
  EXPECT_EQ(batcher.usage().step_rows, kRows);
  EXPECT_EQ(batcher.usage().step_batches, batcher.batches());
  EXPECT_EQ(batcher.usage().encode_rows, 0);
  for (int i = 0; i < kRows; ++i) {
    EXPECT_TRUE(torch::allclose(got[i], want[i], 1e-4, 1e-5)) << i;
    EXPECT_TRUE(torch::allclose(states[i].h, expected[i].h, 1e-4, 1e-5)) << i;
  }
}

}  // namespace
}  // namespace navchat::agents
