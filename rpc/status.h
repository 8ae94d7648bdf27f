// The one bridge between absl::Status and grpc::Status: codes line up one to one (pinned by
// static_asserts in status.cc); messages longer than kMaxErrorMessage are cut.
#ifndef NAVCHAT_RPC_STATUS_H_
#define NAVCHAT_RPC_STATUS_H_

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "grpcpp/support/status.h"

namespace navchat::rpc {

inline constexpr size_t kMaxErrorMessage = 1024;

grpc::Status ToGrpc(const absl::Status& status);
absl::Status FromGrpc(const grpc::Status& status);
// FromGrpc with `where` ("guide Answer") before the message.
absl::Status FromGrpc(const grpc::Status& status, absl::string_view where);
// A status from a google.rpc.Code carried in a message (a Play stream's or ActBatch's per-item code);
// a number that is no code is Unknown.
absl::Status FromCode(int code, absl::string_view message);
// The same status with `where` before its message (OK stays OK).
absl::Status Annotate(const absl::Status& status, absl::string_view where);

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_STATUS_H_
