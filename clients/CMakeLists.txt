# navchat::clients — the navchat command line and its user-facing clients: evaluation (runner and
# writers over the game engine), replay, the launcher, maps. It reaches the services through the
# engine's gRPC ports and rpc; simulator/ only for the offline data tools.
# The play page (clients/human_page) compiled in as string constants.
set(NAVCHAT_PAGE_CC ${CMAKE_CURRENT_BINARY_DIR}/human_page.cc)
add_custom_command(OUTPUT ${NAVCHAT_PAGE_CC}
  COMMAND ${CMAKE_COMMAND} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/human_page -DOUT=${NAVCHAT_PAGE_CC}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_page.cmake
  DEPENDS human_page/index.html human_page/app.js human_page/app.css embed_page.cmake
  COMMENT "human_page.cc: the play page")
# The rating page (clients/rate_page, navchat human rate) likewise.
set(NAVCHAT_RATE_PAGE_CC ${CMAKE_CURRENT_BINARY_DIR}/rate_page.cc)
add_custom_command(OUTPUT ${NAVCHAT_RATE_PAGE_CC}
  COMMAND ${CMAKE_COMMAND} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/rate_page -DOUT=${NAVCHAT_RATE_PAGE_CC}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/rate_page/embed.cmake
  DEPENDS rate_page/index.html rate_page/app.js rate_page/app.css rate_page/embed.cmake
  COMMENT "rate_page.cc: the rating page")
# The real data's manifest (clients/data_manifest.json) compiled in for `navchat data`.
set(NAVCHAT_MANIFEST_CC ${CMAKE_CURRENT_BINARY_DIR}/data_manifest.cc)
add_custom_command(OUTPUT ${NAVCHAT_MANIFEST_CC}
  COMMAND ${CMAKE_COMMAND} -DIN=${CMAKE_CURRENT_SOURCE_DIR}/data_manifest.json -DOUT=${NAVCHAT_MANIFEST_CC}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_manifest.cmake
  DEPENDS data_manifest.json embed_manifest.cmake
  COMMENT "data_manifest.cc: the real data's manifest")
add_library(navchat_clients map_render.cc evaluation.cc launcher.cc play_commands.cc demo.cc plot.cc player_input.cc
  human.cc human_web.cc human_commands.cc human_rate.cc ${NAVCHAT_RATE_PAGE_CC} ${NAVCHAT_PAGE_CC} data_commands.cc ${NAVCHAT_MANIFEST_CC})
add_library(navchat::clients ALIAS navchat_clients)
target_link_libraries(navchat_clients PUBLIC navchat::engine navchat::rpc navchat::proto absl::statusor absl::time
  PRIVATE ${OpenCV_LIBS} nlohmann_json::nlohmann_json CLI11::CLI11 PkgConfig::httplib OpenSSL::Crypto)
target_include_directories(navchat_clients SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

add_executable(navchat navchat_main.cc)
target_link_libraries(navchat PRIVATE navchat::simulator navchat::clients CLI11::CLI11 nlohmann_json::nlohmann_json)

add_executable(clients_human_test human_test.cc)
target_link_libraries(clients_human_test PRIVATE navchat::clients navchat::simulator GTest::gtest_main GTest::gmock)
gtest_discover_tests(clients_human_test DISCOVERY_TIMEOUT 60)
add_executable(clients_plot_test plot_test.cc)
target_link_libraries(clients_plot_test PRIVATE navchat::clients ${OpenCV_LIBS} GTest::gtest_main GTest::gmock)
target_include_directories(clients_plot_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
gtest_discover_tests(clients_plot_test DISCOVERY_TIMEOUT 60)
