# The real data (docs/data.md): -DNAVCHAT_DATA_DIR=DIR, or NAVCHAT_DATA_DIR=DIR in cmake's environment
# (default ../shared/data). Every real-data test reads it from there; RealDataPresent fails when it is missing.
if(DEFINED ENV{NAVCHAT_DATA_DIR} AND NOT "$ENV{NAVCHAT_DATA_DIR}" STREQUAL "")
  set(_navchat_cwd "$ENV{PWD}")  # a relative path is the shell's, as with -D
  if(_navchat_cwd STREQUAL "")
    set(_navchat_cwd "${CMAKE_SOURCE_DIR}")
  endif()
  get_filename_component(_navchat_data "$ENV{NAVCHAT_DATA_DIR}" ABSOLUTE BASE_DIR "${_navchat_cwd}")
  set(NAVCHAT_DATA_DIR "${_navchat_data}" CACHE PATH
      "Real data folder (matterport/, cvdn/, ndh/) used by tests and benchmarks" FORCE)
endif()
add_test(NAME RealDataPresent COMMAND $<TARGET_FILE:navchat> data verify ${NAVCHAT_DATA_DIR})
set_tests_properties(RealDataPresent PROPERTIES TIMEOUT 60)
# navchat data fetch against a loopback mirror laid out like upstream (corrupted and interrupted files).
add_test(NAME DataFetchTest
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/data_fetch_test.py --navchat $<TARGET_FILE:navchat>
          --manifest ${PROJECT_SOURCE_DIR}/clients/data_manifest.json --data ${NAVCHAT_DATA_DIR})
set_tests_properties(DataFetchTest PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)

add_executable(real_data_test real_data_test.cc)
target_link_libraries(real_data_test PRIVATE navchat::simulator navchat::clients ${OpenCV_LIBS} nlohmann_json::nlohmann_json GTest::gtest_main GTest::gmock)
target_include_directories(real_data_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
gtest_discover_tests(real_data_test
  DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "NAVCHAT_DATA_DIR=${NAVCHAT_DATA_DIR}")
target_compile_definitions(real_data_test PRIVATE
  NAVCHAT_PYTHON="${NAVCHAT_PYTHON}" NAVCHAT_NLTK_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/nltk_bleu.py"
  NAVCHAT_DEFAULT_DATA_DIR="${NAVCHAT_DATA_DIR}")

add_test(NAME cli_test
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.py --navchat $<TARGET_FILE:navchat> --data ${NAVCHAT_DATA_DIR})

add_executable(sim_server_test sim_server_test.cc)
target_link_libraries(sim_server_test PRIVATE navchat::sim_client navchat::server GTest::gtest_main GTest::gmock)
gtest_discover_tests(sim_server_test DISCOVERY_TIMEOUT 60)

add_executable(sim_server_session_test sim_server_session_test.cc)
target_link_libraries(sim_server_session_test PRIVATE navchat::sim_client navchat::server PkgConfig::httplib
  GTest::gtest_main GTest::gmock)
gtest_discover_tests(sim_server_session_test DISCOVERY_TIMEOUT 60)

add_test(NAME python_interop_test
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/python_interop_test.py
          --sim $<TARGET_FILE:navchat-sim> --proto-dir ${PROJECT_SOURCE_DIR}/proto)
set_tests_properties(python_interop_test PROPERTIES TIMEOUT 60)

add_test(NAME two_replica_resume_test
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/two_replica_resume_test.py
          --sim $<TARGET_FILE:navchat-sim> --proto-dir ${PROJECT_SOURCE_DIR}/proto)
set_tests_properties(two_replica_resume_test PROPERTIES TIMEOUT 60)

add_test(NAME e2e_test
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/e2e_test.py --bin ${PROJECT_BINARY_DIR} --proto-dir ${PROJECT_SOURCE_DIR}/proto)
set_tests_properties(e2e_test PROPERTIES TIMEOUT 300)

# The NDH task on the real data: the scorer against tasks/NDH/eval.py's definitions on every val_seen
# instance; eval --task ndh through the coordinator, --sim, shards, resume and a hidden split.
add_test(NAME ndh_test
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/ndh_test.py --bin ${PROJECT_BINARY_DIR}
          --proto-dir ${PROJECT_SOURCE_DIR}/proto --data ${NAVCHAT_DATA_DIR})
set_tests_properties(ndh_test PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)

# Both agent servers on loopback against a real simulator server.
add_executable(agent_service_test agent_service_test.cc)
target_link_libraries(agent_service_test PRIVATE navchat_agent_service navchat::server GTest::gtest_main GTest::gmock)
target_precompile_headers(agent_service_test REUSE_FROM navchat_agents)
gtest_discover_tests(agent_service_test DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 300)

# The folders' layers: who may include whom (docs/architecture.md).
add_test(NAME LayersTest COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.py ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})

# deploy/install-deps.sh installs every program the tests, .ci/run, README, bench/ and deploy/ scripts run:
# each one's Debian package is in its list or in minbase (read from the files, whatever this machine has).
add_test(NAME InstallDepsCoversTestPrograms
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/external_programs_test.py ${PROJECT_SOURCE_DIR})
set_tests_properties(InstallDepsCoversTestPrograms PROPERTIES TIMEOUT 60)

# People as players: the terminal clients through tmux, the play page in headless Chromium.
foreach(pair "Guide;guide" "Navigator;navigator" "CtrlC;ctrl-c")
  list(GET pair 0 name)
  list(GET pair 1 case)
  add_test(NAME HumanTerminal${name}
    COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/human_terminal_test.py --bin ${PROJECT_BINARY_DIR} ${case})
  set_tests_properties(HumanTerminal${name} PROPERTIES TIMEOUT 300)
endforeach()
add_test(NAME BrowserHumanWeb
  COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/browser/human_web_test.mjs --bin ${PROJECT_BINARY_DIR}
          --screenshots ${PROJECT_BINARY_DIR}/tests/screenshots)
set_tests_properties(BrowserHumanWeb PROPERTIES TIMEOUT 300)
# The timed study run on the real houses: two simulated people play queues of 5 whole games, against
# each other and against agents, every game recorded once (docs/human.md).
add_test(NAME BrowserHumanStudy
  COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/browser/human_study_run.mjs --bin ${PROJECT_BINARY_DIR}
          --data ${NAVCHAT_DATA_DIR} --sim-episodes val_seen=${NAVCHAT_DATA_DIR}/ndh/val_seen.json --games 5)
set_tests_properties(BrowserHumanStudy PROPERTIES TIMEOUT 900)
# A guide that only serves is told when its game ends (tmux).
add_test(NAME HumanServeOnly
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/human_serve_only_test.py --bin ${PROJECT_BINARY_DIR})
set_tests_properties(HumanServeOnly PROPERTIES TIMEOUT 300)
# navchat human rate: the study, its files and figures (gtest), and the rating page with two raters in Chromium.
add_executable(human_rate_test human_rate_test.cc)
target_link_libraries(human_rate_test PRIVATE navchat::clients GTest::gtest_main GTest::gmock)
gtest_discover_tests(human_rate_test DISCOVERY_TIMEOUT 60)
add_test(NAME BrowserHumanRate
  COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/browser/human_rate_test.mjs --bin ${PROJECT_BINARY_DIR}
          --screenshots ${PROJECT_BINARY_DIR}/tests/screenshots)
set_tests_properties(BrowserHumanRate PROPERTIES TIMEOUT 300)
# The HTTP ports through real sockets: SecurityRegression.* checks of issue #30's HTTP findings.
add_test(NAME HttpSecurityRegressionTest
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/http_security_test.py --bin ${PROJECT_BINARY_DIR})
set_tests_properties(HttpSecurityRegressionTest PROPERTIES TIMEOUT 300)

add_test(NAME LeastPrivilegeTest
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/least_privilege_test.py --bin ${PROJECT_BINARY_DIR}
          --proto-dir ${PROJECT_SOURCE_DIR}/proto)

# The four processes over mutual TLS (certificates made by openssl); /metrics (promtool) and health.
add_test(NAME MutualTlsTest
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/mtls_test.py --bin ${PROJECT_BINARY_DIR}
          --proto-dir ${PROJECT_SOURCE_DIR}/proto)
set_tests_properties(MutualTlsTest PROPERTIES TIMEOUT 300)

# Scale-out: 3 simulator and 2 navigator replicas on round_robin; one of each killed mid-evaluation.
add_test(NAME ReplicasTest
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/replicas_test.py --bin ${PROJECT_BINARY_DIR}
          --proto-dir ${PROJECT_SOURCE_DIR}/proto)
set_tests_properties(ReplicasTest PROPERTIES TIMEOUT 900)

# Load and soak, 30 s (bench/soak.sh runs 10 minutes by default): 1,000 sessions from 64 threads, no error,
# the server's memory flat.
add_test(NAME SoakTest COMMAND bash ${PROJECT_SOURCE_DIR}/bench/soak.sh 30)
set_tests_properties(SoakTest PROPERTIES TIMEOUT 120 ENVIRONMENT "BUILD=${PROJECT_BINARY_DIR}")

# libFuzzer targets: only in a clang build configured with -DNAVCHAT_FUZZ=ON (bench/fuzz.sh).
if(NAVCHAT_FUZZ)
  add_subdirectory(fuzz)
endif()

# Issue #30's gRPC regressions (the guide held to the game, per-credential limits, malformed input).
add_executable(security_regression_test security_regression_test.cc)
target_link_libraries(security_regression_test PRIVATE navchat::sim_client navchat::server navchat::coordinator
                      GTest::gtest_main GTest::gmock)
gtest_discover_tests(security_regression_test DISCOVERY_TIMEOUT 60)

# navchat demo, briefly (20 training iterations, 2 games): its story's figures are the games' own, a rerun
# tells the same story without playing again.
add_test(NAME DemoStoryTest COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/demo_test.py --navchat $<TARGET_FILE:navchat>)
set_tests_properties(DemoStoryTest PROPERTIES TIMEOUT 900)
