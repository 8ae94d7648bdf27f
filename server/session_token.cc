#include "server/session_token.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>

#include <vector>

#include "absl/status/status.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "navchat/v1/session_token.pb.h"
#include "simulator/json_util.h"

namespace navchat::server {
namespace {

constexpr char kPrefix[] = "v1";
constexpr char kRunPrefix[] = "r1";
constexpr char kGamePrefix[] = "g1";
constexpr int kVersion = 1;

absl::Status Malformed(absl::string_view why) {
  return absl::InvalidArgumentError(absl::StrCat("token: ", why));
}

// Base64url exactly as Sign writes it: the url-safe alphabet, no padding, canonical trailing bits. A
// token is one text only: standard base64 ('+', '/', '=') or another spelling of the same bytes is refused.
bool StrictWebSafeUnescape(absl::string_view text, std::string* out) {
  for (char c : text) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-' || c == '_';
    if (!ok) return false;
  }
  if (!absl::WebSafeBase64Unescape(text, out)) return false;
  return absl::WebSafeBase64Escape(*out) == text;
}

}  // namespace

absl::StatusOr<TokenSigner> TokenSigner::FromKey(std::string key) {
  if (key.size() < kMinKeyBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("token signing key: ", key.size(), " bytes, at least ", kMinKeyBytes, " needed"));
  }
  return TokenSigner(std::move(key));
}

absl::StatusOr<TokenSigner> TokenSigner::FromFile(const std::string& path) {
  absl::StatusOr<std::string> key = sim::json::ReadFile(path);
  if (!key.ok()) return key.status();
  while (!key->empty() && (key->back() == '\n' || key->back() == '\r')) key->pop_back();
  absl::StatusOr<TokenSigner> signer = FromKey(*std::move(key));
  if (!signer.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", signer.status().message()));
  return signer;
}

TokenSigner TokenSigner::Random() {
  std::string key(kMinKeyBytes, '\0');
  RAND_bytes(reinterpret_cast<unsigned char*>(key.data()), static_cast<int>(key.size()));
  return TokenSigner(std::move(key));
}

std::string TokenSigner::Mac(absl::string_view payload) const {
  unsigned char out[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  HMAC(EVP_sha256(), key_.data(), static_cast<int>(key_.size()),
       reinterpret_cast<const unsigned char*>(payload.data()), payload.size(), out, &len);
  return std::string(reinterpret_cast<const char*>(out), len);
}

std::string TokenSigner::Sign(const SessionSnapshot& s, absl::Time issued, absl::Time expires) const {
  v1::SessionToken t;
  t.set_version(kVersion);
  t.set_episode_id(s.episode_id);
  t.set_scan(s.scan);
  t.set_owner(s.owner);
  t.set_guide(s.guide);
  for (const std::string& v : s.trajectory) t.add_trajectory(v);
  t.set_viewpoint(s.viewpoint);
  t.set_heading_step(s.heading_step);
  t.set_elevation_level(s.elevation_level);
  t.set_steps(s.steps);
  t.set_stopped(s.stopped);
  t.set_run(s.run);
  t.set_fork(!s.root);
  t.set_session_id(s.id);
  t.set_game(s.game);
  t.set_ask_every(s.rules.ask_every);
  t.set_max_exchanges(s.rules.max_exchanges);
  t.set_answers_per_question(s.rules.answers_per_question);
  t.set_exchanges(s.count.exchanges);
  t.set_answered_at_step(s.count.answered_at_step);
  t.set_answers_at_step(s.count.answers_at_step);
  t.set_issued_unix(absl::ToUnixSeconds(issued));
  t.set_expires_unix(absl::ToUnixSeconds(expires));
  const std::string payload = absl::StrCat(kPrefix, ".", absl::WebSafeBase64Escape(t.SerializeAsString()));
  return absl::StrCat(payload, ".", absl::WebSafeBase64Escape(Mac(payload)));
}

absl::StatusOr<SessionSnapshot> TokenSigner::Verify(absl::string_view token, absl::Time now) const {
  if (token.empty()) return Malformed("empty");
  std::vector<absl::string_view> parts = absl::StrSplit(token, '.');
  if (parts.size() != 3 || parts[0] != kPrefix) {
    return Malformed("not a navchat session token (expected v1.<payload>.<signature>)");
  }
  const absl::string_view signed_part = token.substr(0, parts[0].size() + 1 + parts[1].size());
  std::string mac, bytes;
  if (!StrictWebSafeUnescape(parts[2], &mac) || !StrictWebSafeUnescape(parts[1], &bytes)) {
    return Malformed("not base64url (the url-safe alphabet, unpadded, as the server wrote it)");
  }
  const std::string expected = Mac(signed_part);
  if (mac.size() != expected.size() || CRYPTO_memcmp(mac.data(), expected.data(), mac.size()) != 0) {
    return Malformed("signature does not match: the token was altered, or signed by a server with another key");
  }
  v1::SessionToken t;
  if (!t.ParseFromString(bytes) || t.version() != kVersion) return Malformed("unreadable payload");
  if (absl::FromUnixSeconds(t.expires_unix()) < now) {
    return absl::FailedPreconditionError(
        absl::StrCat("token: expired at ", absl::FormatTime(absl::FromUnixSeconds(t.expires_unix()))));
  }
  SessionSnapshot s;
  s.episode_id = t.episode_id();
  s.scan = t.scan();
  s.owner = t.owner();
  s.guide = t.guide();
  s.trajectory.assign(t.trajectory().begin(), t.trajectory().end());
  s.viewpoint = t.viewpoint();
  s.heading_step = t.heading_step();
  s.elevation_level = t.elevation_level();
  s.steps = t.steps();
  s.stopped = t.stopped();
  s.run = t.run();
  s.root = !t.fork();
  s.id = t.session_id();
  s.game = t.game();
  s.rules = {t.ask_every(), t.max_exchanges(), t.answers_per_question()};
  s.count = {t.exchanges(), t.answered_at_step(), t.answers_at_step()};
  return s;
}

std::string TokenSigner::SignRun(const RunInfo& run, const std::string& nonce) const {
  v1::RunToken t;
  t.set_version(kVersion);
  t.set_nonce(nonce);
  t.set_split(run.split);
  t.set_evaluator(run.evaluator);
  t.set_created_unix(absl::ToUnixSeconds(run.created));
  t.set_max_actions(run.max_actions);
  t.set_hidden(run.hidden);
  const std::string payload = absl::StrCat(kRunPrefix, ".", absl::WebSafeBase64Escape(t.SerializeAsString()));
  return absl::StrCat(payload, ".", absl::WebSafeBase64Escape(Mac(payload)));
}

absl::StatusOr<RunInfo> TokenSigner::VerifyRun(absl::string_view id) const {
  std::vector<absl::string_view> parts = absl::StrSplit(id, '.');
  if (parts.size() != 3 || parts[0] != kRunPrefix) {
    return absl::NotFoundError(absl::StrCat("run_id: '", id.substr(0, 40), "' is not an evaluation run's id (CreateRun)"));
  }
  std::string mac, bytes;
  if (!StrictWebSafeUnescape(parts[2], &mac) || !StrictWebSafeUnescape(parts[1], &bytes)) {
    return absl::InvalidArgumentError("run_id: not base64url (the url-safe alphabet, unpadded, as the server wrote it)");
  }
  const std::string expected = Mac(id.substr(0, parts[0].size() + 1 + parts[1].size()));
  if (mac.size() != expected.size() || CRYPTO_memcmp(mac.data(), expected.data(), mac.size()) != 0) {
    return absl::InvalidArgumentError(
        "run_id: signature does not match: altered, or made by a server with another token key");
  }
  v1::RunToken t;
  if (!t.ParseFromString(bytes) || t.version() != kVersion) return absl::InvalidArgumentError("run_id: unreadable");
  return RunInfo{std::string(id), t.split(), t.evaluator(), absl::FromUnixSeconds(t.created_unix()), t.max_actions(), t.hidden()};
}

namespace {

constexpr char kGameKeyLabel[] = "navchat game token v1";

std::string HmacSha256(absl::string_view key, absl::string_view data) {
  unsigned char out[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), reinterpret_cast<const unsigned char*>(data.data()),
       data.size(), out, &len);
  return std::string(reinterpret_cast<const char*>(out), len);
}

}  // namespace

absl::StatusOr<GameTokenSigner> GameTokenSigner::FromKey(std::string key) {
  if (key.size() < TokenSigner::kMinKeyBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("game token key: ", key.size(), " bytes, at least ", TokenSigner::kMinKeyBytes, " needed"));
  }
  return GameTokenSigner(HmacSha256(key, kGameKeyLabel));
}

absl::StatusOr<GameTokenSigner> GameTokenSigner::FromFile(const std::string& path) {
  absl::StatusOr<std::string> key = ReadKeyFile(path);
  if (!key.ok()) return key.status();
  return FromKey(*std::move(key));
}

std::string GameTokenSigner::Sign(const Game& game, absl::Time issued) const {
  v1::GameToken t;
  t.set_version(kVersion);
  t.set_game(game.game);
  t.set_coordinator(game.coordinator);
  t.set_issued_unix(absl::ToUnixSeconds(issued));
  t.set_expires_unix(absl::ToUnixSeconds(game.expires));
  const std::string payload = absl::StrCat(kGamePrefix, ".", absl::WebSafeBase64Escape(t.SerializeAsString()));
  return absl::StrCat(payload, ".", absl::WebSafeBase64Escape(HmacSha256(mac_key_, payload)));
}

absl::StatusOr<GameTokenSigner::Game> GameTokenSigner::Verify(absl::string_view token, absl::Time now) const {
  std::vector<absl::string_view> parts = absl::StrSplit(token, '.');
  if (parts.size() != 3 || parts[0] != kGamePrefix) {
    return absl::InvalidArgumentError("game token: not a navchat game token (expected g1.<payload>.<signature>)");
  }
  std::string mac, bytes;
  if (!StrictWebSafeUnescape(parts[2], &mac) || !StrictWebSafeUnescape(parts[1], &bytes)) {
    return absl::InvalidArgumentError("game token: not base64url (the url-safe alphabet, unpadded)");
  }
  const std::string expected = HmacSha256(mac_key_, token.substr(0, parts[0].size() + 1 + parts[1].size()));
  if (mac.size() != expected.size() || CRYPTO_memcmp(mac.data(), expected.data(), mac.size()) != 0) {
    return absl::InvalidArgumentError(
        "game token: signature does not match: altered, or made with another key than this simulator's "
        "--game-token-key-file (the coordinator's)");
  }
  v1::GameToken t;
  if (!t.ParseFromString(bytes) || t.version() != kVersion || t.game().empty()) {
    return absl::InvalidArgumentError("game token: unreadable payload");
  }
  const absl::Time expires = absl::FromUnixSeconds(t.expires_unix());
  if (expires < now) {
    return absl::FailedPreconditionError(absl::StrCat("game token: expired at ", absl::FormatTime(expires)));
  }
  return Game{t.game(), t.coordinator(), expires};
}

absl::StatusOr<std::string> ReadKeyFile(const std::string& path) {
  absl::StatusOr<std::string> key = sim::json::ReadFile(path);
  if (!key.ok()) return key.status();
  while (!key->empty() && (key->back() == '\n' || key->back() == '\r')) key->pop_back();
  if (key->size() < TokenSigner::kMinKeyBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": key of ", key->size(), " bytes, at least ", TokenSigner::kMinKeyBytes, " needed"));
  }
  return key;
}

}  // namespace navchat::server
