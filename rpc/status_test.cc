#include "rpc/status.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace navchat::rpc {
namespace {

TEST(RpcStatusTest, CodesCrossTheBridgeBothWays) {
  for (absl::StatusCode code : {absl::StatusCode::kInvalidArgument, absl::StatusCode::kNotFound,
                                absl::StatusCode::kPermissionDenied, absl::StatusCode::kUnavailable,
                                absl::StatusCode::kUnauthenticated, absl::StatusCode::kResourceExhausted}) {
    const absl::Status back = FromGrpc(ToGrpc(absl::Status(code, "why")));
    EXPECT_EQ(back.code(), code);
    EXPECT_EQ(back.message(), "why");
  }
  EXPECT_TRUE(ToGrpc(absl::OkStatus()).ok());
  EXPECT_TRUE(FromGrpc(grpc::Status::OK).ok());
}

TEST(RpcStatusTest, LongMessagesAreCutAndPlacesNamed) {
  const grpc::Status g = ToGrpc(absl::InternalError(std::string(5000, 'x')));
  EXPECT_EQ(g.error_message().size(), kMaxErrorMessage);
  EXPECT_THAT(g.error_message(), ::testing::EndsWith("..."));
  const absl::Status s = FromGrpc(grpc::Status(grpc::StatusCode::NOT_FOUND, "no such session"), "simulator Act");
  EXPECT_EQ(s.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(s.message(), "simulator Act: no such session");
  EXPECT_TRUE(Annotate(absl::OkStatus(), "x").ok());
  EXPECT_EQ(FromCode(5, "gone").code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(FromCode(0, "").ok());
  EXPECT_EQ(FromCode(99, "odd").code(), absl::StatusCode::kUnknown);
}

}  // namespace
}  // namespace navchat::rpc
