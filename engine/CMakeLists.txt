# navchat::engine — the game engine: Algorithm 1 and RMM branches over three ports (simulator,
# navigator, guide), their gRPC adapters and the in-process simulator, and the evaluation's aggregator.
add_library(navchat_engine aggregate.cc convert.cc game.cc grpc_ports.cc local_simulator.cc options.cc)
add_library(navchat::engine ALIAS navchat_engine)
target_link_libraries(navchat_engine
  PUBLIC navchat::sim_client navchat::sim_core navchat::rpc navchat::proto navchat::simulator
         absl::statusor absl::synchronization absl::time)

add_executable(engine_test game_test.cc aggregate_test.cc)
target_link_libraries(engine_test PRIVATE navchat::engine GTest::gtest_main GTest::gmock)
gtest_discover_tests(engine_test DISCOVERY_TIMEOUT 60)
