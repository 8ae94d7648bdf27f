# libFuzzer targets (clang-14, -DNAVCHAT_FUZZ=ON; bench/fuzz.sh configures, builds and runs them): the
# loaders, session tokens, the vocabulary reader, the simulator's request handling, the HTTP front's
# parsers and the web page's request bodies.
set(NAVCHAT_FUZZ_TARGETS fuzz_connectivity fuzz_annotations fuzz_episodes fuzz_session_token fuzz_vocab fuzz_sim_rpc
    fuzz_http fuzz_web_api)
foreach(t ${NAVCHAT_FUZZ_TARGETS})
  add_executable(${t} ${t}.cc)
  target_link_options(${t} PRIVATE -fsanitize=fuzzer)
endforeach()
foreach(t fuzz_connectivity fuzz_annotations fuzz_episodes)
  target_link_libraries(${t} PRIVATE navchat::simulator)
endforeach()
target_link_libraries(fuzz_session_token PRIVATE navchat::server)
target_link_libraries(fuzz_sim_rpc PRIVATE navchat::server)
# The vocabulary reader without the rest of navchat::agents (LibTorch).
target_sources(fuzz_vocab PRIVATE ${PROJECT_SOURCE_DIR}/agents/tokenizer.cc)
target_include_directories(fuzz_vocab PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fuzz_vocab PRIVATE navchat::simulator absl::flat_hash_map absl::statusor absl::strings)
target_link_libraries(fuzz_http PRIVATE navchat::rpc)
# The web page's body checks without the rest of navchat::clients (OpenCV, the engine).
target_sources(fuzz_web_api PRIVATE ${PROJECT_SOURCE_DIR}/clients/player_input.cc)
target_include_directories(fuzz_web_api PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fuzz_web_api PRIVATE absl::statusor absl::strings nlohmann_json::nlohmann_json)
add_custom_target(fuzz_all DEPENDS ${NAVCHAT_FUZZ_TARGETS})
