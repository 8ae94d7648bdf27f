# navchat::rpc — what every gRPC process shares: the status bridge, server start-up and signal-driven
# shutdown, health and /metrics, bearer tokens, channels (TLS, retry policy, wait-for-ready), credential
# files, the shared flags.
add_library(navchat_rpc auth.cc status.cc serve.cc channel.cc flags.cc metrics.cc http_front.cc)
add_library(navchat::rpc ALIAS navchat_rpc)
target_include_directories(navchat_rpc PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(navchat_rpc
  PUBLIC absl::status absl::statusor absl::strings absl::time absl::flat_hash_map gRPC::grpc++ gRPC::grpc++_reflection
         CLI11::CLI11
  PRIVATE nlohmann_json::nlohmann_json spdlog::spdlog PkgConfig::httplib OpenSSL::SSL OpenSSL::Crypto absl::synchronization)

add_executable(rpc_test status_test.cc channel_test.cc http_front_test.cc auth_test.cc)
target_link_libraries(rpc_test PRIVATE navchat::rpc GTest::gtest_main GTest::gmock nlohmann_json::nlohmann_json PkgConfig::httplib)
gtest_discover_tests(rpc_test DISCOVERY_TIMEOUT 60)
