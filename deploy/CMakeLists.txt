# The deploy files (compose, Kubernetes, Prometheus, the image) render with their tools, and every command
# line in them parses with the binaries of this build (their NAVCHAT_CHECK_FLAGS=1 mode).
add_test(NAME DeployManifestsTest
  COMMAND ${NAVCHAT_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/manifests_test.py --build ${PROJECT_BINARY_DIR} --repo ${PROJECT_SOURCE_DIR})
set_tests_properties(DeployManifestsTest PROPERTIES TIMEOUT 180)
