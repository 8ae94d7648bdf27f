// Credentials and roles live in rpc/auth.h (the agent servers and the coordinator check callers too);
// the simulator's code names them in its own namespace, and adds what only it knows: a game-scoped
// token's game (server/session_token.h GameTokens).
#ifndef NAVCHAT_SERVER_AUTH_H_
#define NAVCHAT_SERVER_AUTH_H_

#include <string>
#include <utility>

#include "rpc/auth.h"

namespace navchat::server {

using rpc::Authenticator;
using rpc::ParseRole;
using rpc::RoleName;
using rpc::Role;

// A caller as the simulator sees it: a credential, or a game-scoped token acting as one.
struct Principal : rpc::Principal {
  // Set for a game-scoped token (its `name` is "game:<id>"): the caller reaches the sessions of this
  // game only, and starts or resumes none.
  std::string game;
  // A game token's kind: the coordinator's own (the guide answers on the game's forks for it).
  bool coordinator = false;

  static Principal Of(rpc::Principal p) {
    Principal out;
    static_cast<rpc::Principal&>(out) = std::move(p);
    return out;
  }
};

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_AUTH_H_
