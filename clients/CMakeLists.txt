# navchat::clients — the navchat command line and its user-facing clients: evaluation (runner and
# writers over the game engine), replay, the launcher, maps. It reaches the services through the
# engine's gRPC ports and rpc; simulator/ only for the offline data tools.
add_library(navchat_clients map_render.cc evaluation.cc launcher.cc play_commands.cc plot.cc)
add_library(navchat::clients ALIAS navchat_clients)
target_link_libraries(navchat_clients PUBLIC navchat::engine navchat::rpc navchat::proto absl::statusor absl::time
  PRIVATE ${OpenCV_LIBS} nlohmann_json::nlohmann_json CLI11::CLI11)
target_include_directories(navchat_clients SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

add_executable(navchat navchat_main.cc)
target_link_libraries(navchat PRIVATE navchat::simulator navchat::clients CLI11::CLI11 nlohmann_json::nlohmann_json)
