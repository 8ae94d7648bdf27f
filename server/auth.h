// Credentials and roles live in rpc/auth.h (the agent servers and the coordinator check callers too);
// the simulator's code names them in its own namespace.
#ifndef NAVCHAT_SERVER_AUTH_H_
#define NAVCHAT_SERVER_AUTH_H_

#include "rpc/auth.h"

namespace navchat::server {

using rpc::Authenticator;
using rpc::ParseRole;
using rpc::Principal;
using rpc::Role;
using rpc::RoleName;

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_AUTH_H_
