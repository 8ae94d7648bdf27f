cmake_minimum_required(VERSION 3.25)
project(navchat VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

# Where the real data lives (tests and benchmarks only; the project runs without it).
set(NAVCHAT_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH
    "Real data folder (matterport/, cvdn/, ndh/) used by tests and benchmarks")
# Debian's Python modules (nltk, networkx, grpcio) belong to this interpreter.
set(NAVCHAT_PYTHON "/usr/bin/python3" CACHE FILEPATH "Python with python3-nltk and python3-networkx")

find_package(Threads REQUIRED)
find_package(absl CONFIG REQUIRED)
find_package(simdjson CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(Eigen3 CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(GTest CONFIG REQUIRED)
find_package(benchmark CONFIG REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
get_target_property(NAVCHAT_GRPC_PLUGIN gRPC::grpc_cpp_plugin LOCATION)
find_package(OpenSSL REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(spdlog CONFIG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(httplib REQUIRED IMPORTED_TARGET cpp-httplib)

enable_testing()
include(GoogleTest)

option(NAVCHAT_FUZZ "build the libFuzzer targets of tests/fuzz (clang; bench/fuzz.sh)" OFF)

add_subdirectory(proto)
add_subdirectory(simulator)
add_subdirectory(rpc)
add_subdirectory(sim_client)
add_subdirectory(server)
add_subdirectory(engine)
add_subdirectory(agents)
add_subdirectory(clients)
add_subdirectory(tests)
add_subdirectory(bench)
add_subdirectory(python)
add_subdirectory(deploy)

# What `navchat demo`, `navchat up` and the recipes run (README command 1 builds only these; the tests and
# benchmarks come with a plain `cmake --build build`).
add_custom_target(apps DEPENDS navchat navchat-sim navchat-coordinator navchat-navigator navchat-guide navchat-train)
