add_library(navchat_clients sim_client.cc)
add_library(navchat::clients ALIAS navchat_clients)
target_link_libraries(navchat_clients PUBLIC navchat::proto navchat::server absl::statusor absl::time)

add_executable(navchat navchat_main.cc)
target_link_libraries(navchat PRIVATE navchat::simulator CLI11::CLI11 nlohmann_json::nlohmann_json)
