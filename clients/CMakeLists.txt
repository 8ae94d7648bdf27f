add_executable(navchat navchat_main.cc)
target_link_libraries(navchat PRIVATE navchat::simulator CLI11::CLI11 nlohmann_json::nlohmann_json)
