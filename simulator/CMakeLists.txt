add_library(navchat_simulator
  bleu.cc
  catalogue.cc
  episode.cc
  episode_gen.cc
  features.cc
  house_gen.cc
  json_util.cc
  language.cc
  metrics.cc
  nav_state.cc
  planner.cc
  sample_world.cc
  scene.cc
  scripted.cc
  world_stats.cc
  world.cc)
add_library(navchat::simulator ALIAS navchat_simulator)
target_include_directories(navchat_simulator PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(navchat_simulator
  PUBLIC Threads::Threads absl::status absl::statusor absl::strings absl::str_format absl::flat_hash_map absl::synchronization Eigen3::Eigen simdjson::simdjson
  PRIVATE nlohmann_json::nlohmann_json)

add_executable(simulator_test
  bleu_test.cc
  episode_test.cc
  language_test.cc
  metrics_test.cc
  nav_state_test.cc
  scene_test.cc
  world_test.cc
  world_gen_test.cc)
target_link_libraries(simulator_test PRIVATE navchat::simulator nlohmann_json::nlohmann_json GTest::gtest_main GTest::gmock)
gtest_discover_tests(simulator_test DISCOVERY_TIMEOUT 60)
