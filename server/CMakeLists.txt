# navchat::sim_core — the simulator's sessions, roles and limits, and the proto <-> domain conversions:
# no gRPC service, no HTTP. The engine's in-process simulator runs on it.
add_library(navchat_sim_core convert.cc simulator_core.cc)
add_library(navchat::sim_core ALIAS navchat_sim_core)
target_link_libraries(navchat_sim_core
  PUBLIC navchat::simulator navchat::proto navchat::rpc absl::synchronization absl::time
  PRIVATE nlohmann_json::nlohmann_json)

# navchat::server — navchat-sim's gRPC service, signed session tokens, /metrics.
add_library(navchat_server session_token.cc simulator_service.cc)
add_library(navchat::server ALIAS navchat_server)
target_link_libraries(navchat_server
  PUBLIC navchat::sim_core navchat::rpc gRPC::grpc++ gRPC::grpc++_reflection
  PRIVATE nlohmann_json::nlohmann_json OpenSSL::Crypto spdlog::spdlog PkgConfig::httplib)

add_executable(navchat-sim navchat_sim_main.cc)
target_link_libraries(navchat-sim PRIVATE navchat::server CLI11::CLI11 spdlog::spdlog)

# navchat::coordinator — the Coordinator service over the game engine; navchat-coordinator.
add_library(navchat_coordinator coordinator_service.cc)
add_library(navchat::coordinator ALIAS navchat_coordinator)
target_link_libraries(navchat_coordinator PUBLIC navchat::engine navchat::rpc navchat::server)

add_executable(navchat-coordinator coordinator_main.cc)
target_link_libraries(navchat-coordinator PRIVATE navchat::coordinator CLI11::CLI11 spdlog::spdlog)
