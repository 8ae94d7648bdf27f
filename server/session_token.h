// Signed session tokens (ExportSession/ResumeSession): "v1.<payload>.<mac>", both base64url, the
// payload a serialized navchat.v1.SessionToken and the mac its HMAC-SHA256 under a key that every
// replica shares. The payload is signed, not encrypted: it holds only what its owner already knows.
#ifndef NAVCHAT_SERVER_SESSION_TOKEN_H_
#define NAVCHAT_SERVER_SESSION_TOKEN_H_

#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "server/simulator_core.h"

namespace navchat::server {

class TokenSigner {
 public:
  static constexpr size_t kMinKeyBytes = 32;
  // InvalidArgument when the key is shorter than kMinKeyBytes.
  static absl::StatusOr<TokenSigner> FromKey(std::string key);
  // The key is the file's bytes (trailing newline dropped); errors name the file.
  static absl::StatusOr<TokenSigner> FromFile(const std::string& path);
  // A random key: tokens resume only on this process.
  static TokenSigner Random();

  std::string Sign(const SessionSnapshot& snapshot, absl::Time issued, absl::Time expires) const;
  // InvalidArgument for a malformed or tampered token (or one signed with another key);
  // FailedPrecondition once expired.
  absl::StatusOr<SessionSnapshot> Verify(absl::string_view token, absl::Time now) const;

  // An evaluation run's public id, "r1.<payload>.<mac>": its fields (not its id) and `nonce`, signed.
  std::string SignRun(const RunInfo& run, const std::string& nonce) const;
  // The run an id names (its id = `id`); NotFound for what is no run id, InvalidArgument when altered
  // or signed with another key.
  absl::StatusOr<RunInfo> VerifyRun(absl::string_view id) const;

 private:
  explicit TokenSigner(std::string key) : key_(std::move(key)) {}
  std::string Mac(absl::string_view payload) const;
  std::string key_;
};

// Game-scoped navigator tokens, "g1.<payload>.<mac>" (server/auth.h Principal::game), under the
// game-token key: a key of its own, never the replicas' token key (the coordinator mints with it, the
// simulators verify with it; neither key signs what the other does). Domain-separated: the mac is keyed
// with HMAC-SHA256(key, "navchat game token v1"), so even one key's bytes given as both would make no
// game token of a state or run id's signature, nor the other way round.
class GameTokenSigner {
 public:
  struct Game {
    std::string game;
    bool coordinator = false;
    absl::Time expires;
  };
  // InvalidArgument when the key is shorter than TokenSigner::kMinKeyBytes.
  static absl::StatusOr<GameTokenSigner> FromKey(std::string key);
  // The key is the file's bytes (trailing newline dropped); errors name the file.
  static absl::StatusOr<GameTokenSigner> FromFile(const std::string& path);

  std::string Sign(const Game& game, absl::Time issued) const;
  // InvalidArgument for a malformed, altered or foreign-key token; FailedPrecondition once expired.
  absl::StatusOr<Game> Verify(absl::string_view token, absl::Time now) const;
  static bool IsGameToken(absl::string_view token) { return token.substr(0, 3) == "g1."; }

 private:
  explicit GameTokenSigner(std::string mac_key) : mac_key_(std::move(mac_key)) {}
  std::string mac_key_;  // HMAC(key, "navchat game token v1")
};

// The key a file holds (trailing newline dropped), at least TokenSigner::kMinKeyBytes; errors name the file.
absl::StatusOr<std::string> ReadKeyFile(const std::string& path);

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_SESSION_TOKEN_H_
