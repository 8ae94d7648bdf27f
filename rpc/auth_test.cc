// Credentials files: tokens in the clear or only their SHA-256 (a callers file that carries no secret),
// and clear errors naming the file and the field for malformed entries.
#include "rpc/auth.h"

#include <cctype>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"

namespace navchat::rpc {
namespace {

using ::testing::HasSubstr;

constexpr char kGuide[] = "guide-token-of-32-characters-abc";
constexpr char kNav[] = "navigator-token-0123456789abcdef";

absl::Status ErrorOf(const nlohmann::json& doc) { return Authenticator::FromJson(doc.dump(), "creds.json").status(); }

TEST(AuthTest, TheSha256HexIsTheStandardDigest) {
  EXPECT_EQ(TokenSha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(TokenSha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(AuthTest, AHashedEntryAuthenticatesItsTokenWithTheSameRoleAndFlags) {
  const nlohmann::json doc = {{"credentials",
                               {{{"name", "guide"}, {"role", "guide"}, {"token_sha256", TokenSha256Hex(kGuide)}, {"trusted", true}},
                                {{"name", "coordinator"}, {"role", "navigator"}, {"token", kNav}}}}};
  absl::StatusOr<Authenticator> auth = Authenticator::FromJson(doc.dump(), "callers.json");
  ASSERT_TRUE(auth.ok()) << auth.status();
  EXPECT_EQ(auth->size(), 2u);
  absl::StatusOr<Principal> guide = auth->Authenticate(std::string("Bearer ") + kGuide);
  ASSERT_TRUE(guide.ok()) << guide.status();
  EXPECT_EQ(guide->name, "guide");
  EXPECT_EQ(guide->role, Role::kGuide);
  EXPECT_TRUE(guide->trusted);
  EXPECT_FALSE(guide->oracle);
  absl::StatusOr<Principal> nav = auth->Authenticate(std::string("Bearer ") + kNav);  // the clear format still works
  ASSERT_TRUE(nav.ok()) << nav.status();
  EXPECT_EQ(nav->role, Role::kNavigator);
  // The hash itself is no credential.
  EXPECT_EQ(auth->Authenticate("Bearer " + TokenSha256Hex(kGuide)).status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(auth->Authenticate("Bearer guide-token-of-32-characters-abd").status().code(), absl::StatusCode::kUnauthenticated);
}

TEST(AuthTest, UpperCaseHexIsTheSameDigest) {
  std::string hex = TokenSha256Hex(kNav);
  for (char& c : hex) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  absl::StatusOr<Authenticator> auth = Authenticator::FromJson(
      nlohmann::json{{"credentials", {{{"name", "n"}, {"role", "navigator"}, {"token_sha256", hex}}}}}.dump(), "c.json");
  ASSERT_TRUE(auth.ok()) << auth.status();
  EXPECT_TRUE(auth->Authenticate(std::string("Bearer ") + kNav).ok());
}

TEST(AuthTest, MalformedEntriesNameTheFileAndTheField) {
  auto entry = [](nlohmann::json extra) {
    nlohmann::json e = {{"name", "n"}, {"role", "navigator"}};
    if (!extra.is_null()) e.update(extra);
    return nlohmann::json{{"credentials", {e}}};
  };
  EXPECT_THAT(ErrorOf(entry({{"token_sha256", "abc"}})).message(),
              HasSubstr("creds.json: credentials[0].token_sha256: expected 64 hex digits"));
  EXPECT_THAT(ErrorOf(entry({{"token_sha256", std::string(64, 'g')}})).message(), HasSubstr("credentials[0].token_sha256"));
  EXPECT_THAT(ErrorOf(entry({{"token_sha256", 5}})).message(), HasSubstr("credentials[0].token_sha256"));
  EXPECT_THAT(ErrorOf(entry({{"token", kNav}, {"token_sha256", TokenSha256Hex(kNav)}})).message(),
              HasSubstr("creds.json: credentials[0]: give token or token_sha256, not both"));
  EXPECT_THAT(ErrorOf(entry({})).message(), HasSubstr("creds.json: credentials[0].token: expected a string (or token_sha256)"));
  EXPECT_THAT(ErrorOf(entry({{"token", 12345678}})).message(), HasSubstr("credentials[0].token: expected a string"));
  EXPECT_THAT(ErrorOf(entry({{"token", "short"}})).message(), HasSubstr("credentials[0].token: shorter than 8 characters"));
  EXPECT_THAT(ErrorOf(entry({{"token", kNav}, {"trusted", 1}})).message(), HasSubstr("credentials[0].trusted: expected true or false"));
  EXPECT_THAT(ErrorOf(nlohmann::json{{"credentials", {"x"}}}).message(), HasSubstr("credentials[0]: expected an object"));
  for (const nlohmann::json& bad : {entry({{"token", kNav}, {"trusted", true}}), entry({{"token_sha256", TokenSha256Hex(kNav)}, {"oracle", true}})}) {
    EXPECT_THAT(ErrorOf(bad).message(), HasSubstr("trusted and oracle are for guide credentials"));
  }
}

TEST(AuthTest, OneTokenGivenTwiceInEitherFormIsRefused) {
  const nlohmann::json doc = {{"credentials",
                               {{{"name", "a"}, {"role", "navigator"}, {"token", kNav}},
                                {{"name", "b"}, {"role", "evaluator"}, {"token_sha256", TokenSha256Hex(kNav)}}}}};
  const absl::Status st = ErrorOf(doc);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(st.message(), HasSubstr("creds.json: credentials[1]: its token is given twice"));
  EXPECT_THAT(Authenticator::FromSpecs({std::string("navigator:a:") + kNav, std::string("admin:b:") + kNav}).status().message(),
              HasSubstr("--credential[1]: its token is given twice"));
}

TEST(AuthTest, LoadCallersReadsAHashedFileAndNamesTheFileOnErrors) {
  const std::string dir = std::filesystem::temp_directory_path() / ("navchat-auth-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string good = dir + "/callers.json", bad = dir + "/bad.json";
  std::ofstream(good) << nlohmann::json{{"credentials", {{{"name", "eval"}, {"role", "evaluator"}, {"token_sha256", TokenSha256Hex(kNav)}}}}}.dump();
  std::ofstream(bad) << R"({"credentials": [{"name": "eval", "role": "evaluator", "token_sha256": "00"}]})";
  absl::StatusOr<std::shared_ptr<const Authenticator>> callers = LoadCallers(good);
  ASSERT_TRUE(callers.ok()) << callers.status();
  EXPECT_EQ((*callers)->Authenticate(std::string("Bearer ") + kNav)->name, "eval");
  EXPECT_THAT(LoadCallers(bad).status().message(), HasSubstr(bad + ": credentials[0].token_sha256"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace navchat::rpc
