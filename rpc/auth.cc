#include "rpc/auth.h"

#include <openssl/evp.h>

#include <algorithm>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/str_join.h"
#include "grpcpp/server_context.h"
#include "nlohmann/json.hpp"
#include "rpc/channel.h"
#include "rpc/serve.h"

namespace navchat::rpc {

absl::string_view RoleName(Role role) {
  switch (role) {
    case Role::kNavigator: return "navigator";
    case Role::kGuide: return "guide";
    case Role::kEvaluator: return "evaluator";
    case Role::kAdmin: return "admin";
  }
  return "unknown";
}

absl::StatusOr<Role> ParseRole(absl::string_view name) {
  for (Role r : {Role::kNavigator, Role::kGuide, Role::kEvaluator, Role::kAdmin}) {
    if (RoleName(r) == name) return r;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("role '", name, "': expected navigator, guide, evaluator or admin"));
}

namespace {

std::string Sha256(absl::string_view text) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int size = 0;
  EVP_Digest(text.data(), text.size(), digest, &size, EVP_sha256(), nullptr);
  return std::string(reinterpret_cast<const char*>(digest), size);
}

// The token's digest; InvalidArgument naming `where` for a token too short to be a secret.
absl::StatusOr<std::string> DigestOfToken(absl::string_view token, absl::string_view where) {
  if (token.size() < 8) return absl::InvalidArgumentError(absl::StrCat(where, ".token: shorter than 8 characters"));
  return Sha256(token);
}

}  // namespace

std::string TokenSha256Hex(absl::string_view token) { return absl::BytesToHexString(Sha256(token)); }

absl::Status Authenticator::Add(std::string digest, Principal principal, absl::string_view where) {
  if (principal.name.empty()) return absl::InvalidArgumentError(absl::StrCat(where, ".name: empty"));
  if (!by_digest_.emplace(std::move(digest), std::move(principal)).second) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": its token is given twice"));
  }
  return absl::OkStatus();
}

absl::StatusOr<Authenticator> Authenticator::FromJson(absl::string_view text, absl::string_view source) {
  nlohmann::json doc = nlohmann::json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) return absl::InvalidArgumentError(absl::StrCat(source, ": invalid JSON"));
  if (!doc.contains("credentials") || !doc["credentials"].is_array()) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": credentials: expected an array"));
  }
  Authenticator auth;
  size_t i = 0;
  for (const auto& c : doc["credentials"]) {
    const std::string where = absl::StrCat(source, ": credentials[", i++, "]");
    if (!c.is_object()) return absl::InvalidArgumentError(absl::StrCat(where, ": expected an object"));
    for (const char* key : {"name", "role"}) {
      if (!c.contains(key) || !c[key].is_string()) {
        return absl::InvalidArgumentError(absl::StrCat(where, ".", key, ": expected a string"));
      }
    }
    for (const char* key : {"trusted", "oracle"}) {
      if (c.contains(key) && !c[key].is_boolean()) {
        return absl::InvalidArgumentError(absl::StrCat(where, ".", key, ": expected true or false"));
      }
    }
    // The token itself, or only its SHA-256 (a file that carries no secret).
    absl::StatusOr<std::string> digest;
    if (c.contains("token") == c.contains("token_sha256")) {
      return absl::InvalidArgumentError(absl::StrCat(where, c.contains("token") ? ": give token or token_sha256, not both"
                                                                                : ".token: expected a string (or token_sha256)"));
    } else if (c.contains("token")) {
      if (!c["token"].is_string()) return absl::InvalidArgumentError(absl::StrCat(where, ".token: expected a string"));
      digest = DigestOfToken(c["token"].get<std::string>(), where);
      if (!digest.ok()) return digest.status();
    } else {
      const nlohmann::json& h = c["token_sha256"];
      std::string hex = h.is_string() ? h.get<std::string>() : "";
      if (hex.size() != 64 || !std::all_of(hex.begin(), hex.end(), [](char ch) { return absl::ascii_isxdigit(ch); })) {
        return absl::InvalidArgumentError(absl::StrCat(where, ".token_sha256: expected 64 hex digits (the token's SHA-256)"));
      }
      digest = absl::HexStringToBytes(hex);
    }
    absl::StatusOr<Role> role = ParseRole(c["role"].get<std::string>());
    if (!role.ok()) return absl::InvalidArgumentError(absl::StrCat(where, ".role: ", role.status().message()));
    Principal p{c["name"].get<std::string>(), *role, c.value("trusted", false), c.value("oracle", false)};
    if ((p.trusted || p.oracle) && p.role != Role::kGuide) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": trusted and oracle are for guide credentials"));
    }
    if (p.trusted && p.oracle) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": an oracle credential cannot be trusted (hidden splits)"));
    }
    absl::Status st = auth.Add(*std::move(digest), std::move(p), where);
    if (!st.ok()) return st;
  }
  return auth;
}

absl::StatusOr<Authenticator> Authenticator::FromSpecs(const std::vector<std::string>& specs) {
  Authenticator auth;
  for (size_t i = 0; i < specs.size(); ++i) {
    std::vector<std::string> parts = absl::StrSplit(specs[i], absl::MaxSplits(':', 2));
    const std::string where = absl::StrCat("--credential[", i, "]");
    if (parts.size() != 3) return absl::InvalidArgumentError(absl::StrCat(where, ": expected role:name:token"));
    bool trusted = false, oracle = false;
    std::string role_name = parts[0];
    if (absl::EndsWith(role_name, "+trusted")) {
      trusted = true;
      role_name.resize(role_name.size() - 8);
    } else if (absl::EndsWith(role_name, "+oracle")) {
      oracle = true;
      role_name.resize(role_name.size() - 7);
    }
    absl::StatusOr<Role> role = ParseRole(role_name);
    if (!role.ok()) return absl::InvalidArgumentError(absl::StrCat(where, ": ", role.status().message()));
    if ((trusted || oracle) && *role != Role::kGuide) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": +trusted and +oracle are for guide credentials"));
    }
    absl::StatusOr<std::string> digest = DigestOfToken(parts[2], where);
    if (!digest.ok()) return digest.status();
    absl::Status st = auth.Add(*std::move(digest), Principal{parts[1], *role, trusted, oracle}, where);
    if (!st.ok()) return st;
  }
  return auth;
}

absl::StatusOr<Principal> Authenticator::Authenticate(absl::string_view header) const {
  constexpr absl::string_view kBearer = "Bearer ";
  if (header.empty()) return absl::UnauthenticatedError("missing 'authorization: Bearer <token>' metadata");
  if (!absl::StartsWith(header, kBearer)) return absl::UnauthenticatedError("authorization metadata is not 'Bearer <token>'");
  // Looked up by digest: the map's comparisons see hashes, never the presented token's prefix.
  auto it = by_digest_.find(Sha256(header.substr(kBearer.size())));
  if (it == by_digest_.end()) return absl::UnauthenticatedError("unknown bearer token");
  return it->second;
}

absl::StatusOr<std::shared_ptr<const Authenticator>> LoadCallers(const std::string& file) {
  if (file.empty()) return std::shared_ptr<const Authenticator>();
  absl::StatusOr<std::string> text = ReadTextFile(file);
  if (!text.ok()) return text.status();
  absl::StatusOr<Authenticator> auth = Authenticator::FromJson(*text, file);
  if (!auth.ok()) return auth.status();
  if (auth->size() == 0) return absl::InvalidArgumentError(absl::StrCat(file, ": no credentials"));
  return std::make_shared<const Authenticator>(*std::move(auth));
}

absl::StatusOr<Principal> AuthorizeCall(const Authenticator* callers, const grpc::ServerContext* context,
                                        absl::string_view rpc, std::initializer_list<Role> roles) {
  if (callers == nullptr) return Principal{};
  absl::StatusOr<std::string> token = BearerToken(context, rpc, "this server checks its callers (--credentials)");
  if (!token.ok()) return token.status();
  absl::StatusOr<Principal> who = callers->Authenticate(absl::StrCat("Bearer ", *token));
  if (!who.ok()) return absl::UnauthenticatedError(absl::StrCat(rpc, ": ", who.status().message()));
  if (who->role == Role::kAdmin) return who;
  std::vector<std::string> names;
  for (Role r : roles) {
    if (who->role == r) return who;
    names.emplace_back(RoleName(r));
  }
  return absl::PermissionDeniedError(absl::StrCat(rpc, " needs the ", absl::StrJoin(names, " or "), " role; '",
                                                  who->name, "' is a ", RoleName(who->role)));
}

}  // namespace navchat::rpc
