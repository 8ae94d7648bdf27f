add_executable(navchat_bench_startup startup_main.cc)
target_link_libraries(navchat_bench_startup PRIVATE navchat::simulator)

add_executable(navchat_bench_simulator simulator_bench.cc)
target_link_libraries(navchat_bench_simulator PRIVATE navchat::simulator benchmark::benchmark)

add_library(navchat_bench_proto navchat/bench/echo.proto)
target_link_libraries(navchat_bench_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_include_directories(navchat_bench_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET navchat_bench_proto LANGUAGE cpp IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})
protobuf_generate(TARGET navchat_bench_proto LANGUAGE grpc GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=${NAVCHAT_GRPC_PLUGIN}" IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})

add_executable(navchat_bench_server server_bench.cc)
target_link_libraries(navchat_bench_server PRIVATE navchat::server navchat_bench_proto benchmark::benchmark)

add_executable(navchat_bench_agents agents_bench.cc)
target_link_libraries(navchat_bench_agents PRIVATE navchat::agents benchmark::benchmark)
target_precompile_headers(navchat_bench_agents REUSE_FROM navchat_agents)

add_executable(navchat_soak soak_main.cc)
target_link_libraries(navchat_soak PRIVATE navchat::sim_client CLI11::CLI11 nlohmann_json::nlohmann_json)
