// Credentials and roles. A caller presents "authorization: Bearer <token>"; the token maps to a named
// principal with one role. Tokens are kept only as their SHA-256, so a credentials file may hold the
// hashes alone (a callers file that carries no secret). Loaded once; thread-safe to read.
#ifndef NAVCHAT_RPC_AUTH_H_
#define NAVCHAT_RPC_AUTH_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace grpc {
class ServerContext;
}

namespace navchat::rpc {

enum class Role { kNavigator, kGuide, kEvaluator, kAdmin };
absl::string_view RoleName(Role role);
absl::StatusOr<Role> ParseRole(absl::string_view name);

struct Principal {
  std::string name;
  Role role = Role::kNavigator;
  bool trusted = false;  // a guide allowed to read planner views of hidden splits
  // A guide credential for an oracle baseline (the teacher navigator): reads the planner view of any
  // session, but never on a hidden split.
  bool oracle = false;
  // Per call, not per credential: the caller keeps its sessions' signed states (the simulator service
  // sets it from the call's "navchat-client-held" metadata); only such a call's views carry states.
  bool keeps_states = false;
};

class Authenticator {
 public:
  // JSON: {"credentials": [{"name": "nav1", "role": "navigator", "token": "...", "trusted": false,
  // "oracle": false}]}; trusted and oracle are for guides, and not both. In place of "token" an entry
  // may give "token_sha256": TokenSha256Hex(token), 64 hex digits. InvalidArgument naming `source` and
  // the field for a malformed entry, a token shorter than 8 characters, or one token given twice.
  static absl::StatusOr<Authenticator> FromJson(absl::string_view json_text, absl::string_view source);
  // "role:name:token" entries (flags); role may end in +trusted or +oracle (guides).
  static absl::StatusOr<Authenticator> FromSpecs(const std::vector<std::string>& specs);

  // Unauthenticated for a missing or unknown token.
  absl::StatusOr<Principal> Authenticate(absl::string_view authorization_header) const;
  size_t size() const { return by_digest_.size(); }

 private:
  absl::Status Add(std::string digest, Principal principal, absl::string_view where);
  absl::flat_hash_map<std::string, Principal> by_digest_;  // the token's SHA-256 (32 bytes) -> who
};

// The SHA-256 of `token` as 64 lower-case hex digits: a credentials entry's "token_sha256".
std::string TokenSha256Hex(absl::string_view token);

// The credentials file (the simulator's format) a server checks its callers against; null for an empty
// path. Errors name the file.
absl::StatusOr<std::shared_ptr<const Authenticator>> LoadCallers(const std::string& file);

// A server's own check of its caller (the agent servers, the coordinator): with `callers` set, the
// call's bearer token must be one of its credentials (UNAUTHENTICATED naming `rpc` otherwise) with one
// of `roles` (admin always passes; PERMISSION_DENIED naming the role needed). Null `callers`: every
// caller passes, and the upstream simulator alone decides. Returns the caller (empty when unchecked).
absl::StatusOr<Principal> AuthorizeCall(const Authenticator* callers, const grpc::ServerContext* context,
                                        absl::string_view rpc, std::initializer_list<Role> roles);

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_AUTH_H_
