// Channels and credentials: the service config gRPC is given, credential files, TLS files named, and a
// call that waits for a server started after it was made (what a restarting agent server needs).
#include "rpc/channel.h"

#include <filesystem>
#include <fstream>
#include <future>
#include <thread>

#include <unistd.h>

#include "gmock/gmock.h"
#include "grpcpp/health_check_service_interface.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "rpc/serve.h"
#include "grpcpp/generic/generic_stub.h"

namespace navchat::rpc {
namespace {

// The health service's Check with an empty request (all its fields default), through a generic stub.
grpc::Status HealthCheck(const std::shared_ptr<grpc::Channel>& channel) {
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  PrepareCall(&context, "token", absl::Seconds(20));
  grpc::Slice empty("");
  grpc::ByteBuffer request(&empty, 1), response;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request, &response,
                 [&](grpc::Status st) { done.set_value(st); });
  return done.get_future().get();
}

using ::testing::HasSubstr;

std::string TempFile(const std::string& name, const std::string& text) {
  const std::string path = std::filesystem::temp_directory_path() / (name + std::to_string(::getpid()));
  std::ofstream(path) << text;
  return path;
}

TEST(RpcChannelTest, TheServiceConfigRetriesUnavailableAndBalancesRoundRobin) {
  const nlohmann::json c = nlohmann::json::parse(ServiceConfigJson({}));
  EXPECT_EQ(c["loadBalancingConfig"][0].begin().key(), "round_robin");
  const nlohmann::json& m = c["methodConfig"][0];
  EXPECT_TRUE(m["waitForReady"].get<bool>());
  EXPECT_EQ(m["retryPolicy"]["retryableStatusCodes"][0], "UNAVAILABLE");
  EXPECT_EQ(m["retryPolicy"]["maxAttempts"], 5);
  const nlohmann::json fast = nlohmann::json::parse(ServiceConfigJson({.wait_for_ready = false}));
  EXPECT_FALSE(fast["methodConfig"][0].contains("waitForReady"));
}

TEST(RpcChannelTest, CredentialsComeFromATokenAFileOrTokensJson) {
  EXPECT_EQ(ReadCredential("abc", "", "navigator").value(), "abc");
  EXPECT_EQ(ReadCredential("", TempFile("navchat-tok", "  secret\n"), "navigator").value(), "secret");
  const std::string tokens = TempFile("navchat-tokens", R"({"navigator": "n1", "evaluator": "e1"})");
  EXPECT_EQ(ReadCredential("", tokens, "evaluator").value(), "e1");
  const absl::Status missing = ReadCredential("", tokens, "admin").status();
  EXPECT_EQ(missing.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(missing.message(), HasSubstr("no \"admin\" token"));
  EXPECT_THAT(ReadCredential("", "/nonexistent/tokens", "navigator").status().message(), HasSubstr("/nonexistent/tokens"));
}

TEST(RpcChannelTest, BadTargetsAndTlsFilesAreNamed) {
  EXPECT_EQ(MakeChannel("").status().code(), absl::StatusCode::kInvalidArgument);
  auto bad = MakeChannel("127.0.0.1:1", {.tls_ca_file = "/nonexistent/ca.pem"});
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.status().message(), HasSubstr("/nonexistent/ca.pem"));
  auto half = MakeChannel("127.0.0.1:1", {.tls_ca_file = TempFile("navchat-ca", "x"), .tls_cert_file = TempFile("navchat-crt", "x")});
  EXPECT_THAT(half.status().message(), HasSubstr("needs its key"));
}

// A call made while nothing listens waits, and succeeds once the server is up (wait-for-ready).
TEST(RpcChannelTest, ACallWaitsForAServerThatComesUp) {
  // A free port: bind one server, note the port, stop it.
  int port = 0;
  {
    auto probe = StartGrpcServer({.address = "127.0.0.1:0"}, {}, &port);
    ASSERT_TRUE(probe.ok()) << probe.status();
    (*probe)->Shutdown();
  }
  auto channel = MakeChannel("127.0.0.1:" + std::to_string(port));
  ASSERT_TRUE(channel.ok());
  std::unique_ptr<grpc::Server> late;
  std::thread starter([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(700));
    int p = 0;
    auto s = StartGrpcServer({.address = "127.0.0.1:" + std::to_string(port)}, {}, &p);
    if (s.ok()) late = *std::move(s);
  });
  const grpc::Status st = HealthCheck(*channel);
  starter.join();
  ASSERT_NE(late, nullptr);
  EXPECT_TRUE(st.ok()) << st.error_message();
  late->Shutdown();

  // Without wait-for-ready the same call to nothing fails at once.
  auto fast = MakeChannel("127.0.0.1:" + std::to_string(port), {.wait_for_ready = false});
  EXPECT_EQ(HealthCheck(*fast).error_code(), grpc::StatusCode::UNAVAILABLE);
}

TEST(RpcServeTest, ASecondServerOnAPortInUseFailsToStart) {
  int port = 0;
  auto first = StartGrpcServer({.address = "127.0.0.1:0"}, {}, &port);
  ASSERT_TRUE(first.ok()) << first.status();
  int again = 0;
  auto second = StartGrpcServer({.address = "127.0.0.1:" + std::to_string(port)}, {}, &again);
  EXPECT_EQ(second.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(second.status().message(), HasSubstr(std::to_string(port)));
  (*first)->Shutdown();
}

}  // namespace
}  // namespace navchat::rpc
