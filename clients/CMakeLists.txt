add_library(navchat_clients sim_client.cc map_render.cc game.cc evaluation.cc coordinator_service.cc launcher.cc
  play_commands.cc)
add_library(navchat::clients ALIAS navchat_clients)
target_link_libraries(navchat_clients PUBLIC navchat::proto navchat::server absl::statusor absl::time
  PRIVATE ${OpenCV_LIBS} nlohmann_json::nlohmann_json CLI11::CLI11)
target_include_directories(navchat_clients SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

add_executable(navchat navchat_main.cc)
target_link_libraries(navchat PRIVATE navchat::simulator navchat::clients CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(navchat PRIVATE NAVCHAT_TRAIN_BINARY="$<TARGET_FILE:navchat-train>")
add_dependencies(navchat navchat-train)

add_executable(navchat-coordinator coordinator_main.cc)
target_link_libraries(navchat-coordinator PRIVATE navchat::clients CLI11::CLI11 spdlog::spdlog)
