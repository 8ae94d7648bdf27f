#include "rpc/status.h"

#include <string>

#include "absl/strings/str_cat.h"

namespace navchat::rpc {

#define NAVCHAT_SAME_CODE(absl_name, grpc_name)                  \
  static_assert(static_cast<int>(absl::StatusCode::absl_name) == \
                static_cast<int>(grpc::StatusCode::grpc_name))
NAVCHAT_SAME_CODE(kOk, OK);
NAVCHAT_SAME_CODE(kCancelled, CANCELLED);
NAVCHAT_SAME_CODE(kInvalidArgument, INVALID_ARGUMENT);
NAVCHAT_SAME_CODE(kDeadlineExceeded, DEADLINE_EXCEEDED);
NAVCHAT_SAME_CODE(kNotFound, NOT_FOUND);
NAVCHAT_SAME_CODE(kPermissionDenied, PERMISSION_DENIED);
NAVCHAT_SAME_CODE(kResourceExhausted, RESOURCE_EXHAUSTED);
NAVCHAT_SAME_CODE(kFailedPrecondition, FAILED_PRECONDITION);
NAVCHAT_SAME_CODE(kUnavailable, UNAVAILABLE);
NAVCHAT_SAME_CODE(kInternal, INTERNAL);
NAVCHAT_SAME_CODE(kDataLoss, DATA_LOSS);
NAVCHAT_SAME_CODE(kUnauthenticated, UNAUTHENTICATED);
#undef NAVCHAT_SAME_CODE

grpc::Status ToGrpc(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  std::string message(status.message());
  if (message.size() > kMaxErrorMessage) message = message.substr(0, kMaxErrorMessage - 3) + "...";
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), message);
}

absl::Status FromGrpc(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

absl::Status FromGrpc(const grpc::Status& status, absl::string_view where) {
  return Annotate(FromGrpc(status), where);
}

absl::Status FromCode(int code, absl::string_view message) {
  if (code == 0) return absl::OkStatus();
  if (code < 0 || code > static_cast<int>(grpc::StatusCode::UNAUTHENTICATED)) {
    return absl::UnknownError(absl::StrCat("code ", code, ": ", message));
  }
  return FromGrpc(grpc::Status(static_cast<grpc::StatusCode>(code), std::string(message)));
}

absl::Status Annotate(const absl::Status& status, absl::string_view where) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(where, ": ", status.message()));
}

}  // namespace navchat::rpc
