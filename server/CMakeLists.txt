add_library(navchat_server
  auth.cc
  grpc_status.cc
  metrics.cc
  serve.cc
  session_token.cc
  simulator_core.cc
  simulator_service.cc)
add_library(navchat::server ALIAS navchat_server)
target_link_libraries(navchat_server
  PUBLIC navchat::simulator navchat::proto absl::synchronization absl::time gRPC::grpc++ gRPC::grpc++_reflection
  PRIVATE nlohmann_json::nlohmann_json OpenSSL::Crypto spdlog::spdlog PkgConfig::httplib)

add_executable(navchat-sim navchat_sim_main.cc)
target_link_libraries(navchat-sim PRIVATE navchat::server CLI11::CLI11 spdlog::spdlog)
