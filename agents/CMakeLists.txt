# navchat::agents — the learned agents (LibTorch, CPU) and what they need. Torch headers stay here.
find_package(Torch REQUIRED GLOBAL)  # GLOBAL: bench/ links the agents too


# Without torch: tokenizer and teacher.
add_library(navchat_agents_core tokenizer.cc teacher.cc blas.cc)
add_library(navchat::agents_core ALIAS navchat_agents_core)
target_link_libraries(navchat_agents_core PUBLIC navchat::simulator)

# The commit goes into its own generated file so that every torch target shares one precompiled header;
# it is read at every build, so checkpoints name the code that trained them.
add_custom_target(navchat_build_info
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DIN=${CMAKE_CURRENT_SOURCE_DIR}/build_info.cc.in
          -DOUT=${CMAKE_CURRENT_BINARY_DIR}/build_info.cc -P ${CMAKE_CURRENT_SOURCE_DIR}/build_info.cmake
  BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/build_info.cc
  COMMENT "build_info.cc: the commit")
add_library(navchat_agents distributed.cc models.cc registry.cc rmm.cc speaker_batcher.cc step_batcher.cc training.cc local_agents.cc rollout.cc
  ${CMAKE_CURRENT_BINARY_DIR}/build_info.cc)
add_library(navchat::agents ALIAS navchat_agents)
add_dependencies(navchat_agents navchat_build_info)
target_link_libraries(navchat_agents PUBLIC navchat::agents_core navchat::engine ${TORCH_LIBRARIES} PRIVATE nlohmann_json::nlohmann_json)
# -pthread (so _REENTRANT) on every torch target, so that those that also link gRPC or spdlog, which add
# it, can use the one precompiled torch header.
target_compile_options(navchat_agents PUBLIC -pthread)
target_precompile_headers(navchat_agents PRIVATE <torch/torch.h>)
set_source_files_properties(${CMAKE_CURRENT_BINARY_DIR}/build_info.cc rollout.cc local_agents.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
# c10d's Gloo process group (Debian's libtorch has it; its headers need libgloo-dev and this define).
set_source_files_properties(distributed.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON COMPILE_DEFINITIONS USE_C10D_GLOO)

add_executable(navchat-train train_main.cc)
target_link_libraries(navchat-train PRIVATE navchat::agents CLI11::CLI11 nlohmann_json::nlohmann_json)
target_precompile_headers(navchat-train REUSE_FROM navchat_agents)

add_executable(agents_core_test tokenizer_test.cc teacher_test.cc)
target_link_libraries(agents_core_test PRIVATE navchat::agents_core GTest::gtest_main GTest::gmock)
gtest_discover_tests(agents_core_test DISCOVERY_TIMEOUT 60)

add_executable(agents_test models_test.cc conformance_test.cc)
target_link_libraries(agents_test PRIVATE navchat::agents GTest::gtest_main GTest::gmock)
target_precompile_headers(agents_test REUSE_FROM navchat_agents)
gtest_discover_tests(agents_test DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 600)

add_executable(agents_local_test local_agents_test.cc)
target_link_libraries(agents_local_test PRIVATE navchat::agents GTest::gtest_main GTest::gmock)
target_precompile_headers(agents_local_test REUSE_FROM navchat_agents)
gtest_discover_tests(agents_local_test DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 300)

# The agent servers (agents/service/): the agents, rpc and sim_client only.
add_library(navchat_agent_service service/agent_service.cc)
target_link_libraries(navchat_agent_service PUBLIC navchat::agents navchat::rpc navchat::sim_client)
target_precompile_headers(navchat_agent_service REUSE_FROM navchat_agents)
foreach(role navigator guide)
  add_executable(navchat-${role} service/agent_main.cc)
  target_link_libraries(navchat-${role} PRIVATE navchat_agent_service CLI11::CLI11 spdlog::spdlog)
  target_compile_definitions(navchat-${role} PRIVATE NAVCHAT_AGENT_ROLE="${role}")
  target_precompile_headers(navchat-${role} REUSE_FROM navchat_agents)
endforeach()

add_executable(agents_rmm_test rmm_test.cc)
target_link_libraries(agents_rmm_test PRIVATE navchat::agents GTest::gtest_main GTest::gmock)
target_precompile_headers(agents_rmm_test REUSE_FROM navchat_agents)
target_compile_definitions(agents_rmm_test PRIVATE NAVCHAT_TRAIN="$<TARGET_FILE:navchat-train>")
add_dependencies(agents_rmm_test navchat-train)
# One BLAS thread a caller: games run many inference threads at once, and OpenBLAS's own pool spins.
gtest_discover_tests(agents_rmm_test DISCOVERY_TIMEOUT 120
  PROPERTIES TIMEOUT 600 ENVIRONMENT "OMP_NUM_THREADS=1;OPENBLAS_NUM_THREADS=1")
