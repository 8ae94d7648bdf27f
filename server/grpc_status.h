// The one bridge between absl::Status and grpc::Status.
#ifndef NAVCHAT_SERVER_GRPC_STATUS_H_
#define NAVCHAT_SERVER_GRPC_STATUS_H_

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace navchat::server {

inline constexpr size_t kMaxErrorMessage = 1024;

grpc::Status ToGrpc(const absl::Status& status);
absl::Status FromGrpc(const grpc::Status& status);

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_GRPC_STATUS_H_
