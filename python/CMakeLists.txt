# The navchat Python package (python/navchat, docs/python.md): its sources copied into the build tree and
# its gRPC stubs generated beside them (protoc + Debian's grpc_python_plugin), so that
# PYTHONPATH=${CMAKE_CURRENT_BINARY_DIR} imports it offline; `cmake --install` puts the same tree in
# <prefix>/lib/python3/dist-packages (pip install --no-deps --no-build-isolation ./python is the other way).
find_program(NAVCHAT_GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)
set(NAVCHAT_PY_OUT ${CMAKE_CURRENT_BINARY_DIR})
set(NAVCHAT_PROTO_DIR ${PROJECT_SOURCE_DIR}/proto)

file(GLOB NAVCHAT_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/navchat/*.py)
set(copied)
foreach(src ${NAVCHAT_PY_SOURCES})
  get_filename_component(name ${src} NAME)
  add_custom_command(OUTPUT ${NAVCHAT_PY_OUT}/navchat/${name}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${src} ${NAVCHAT_PY_OUT}/navchat/${name}
    DEPENDS ${src} COMMENT "navchat python: ${name}" VERBATIM)
  list(APPEND copied ${NAVCHAT_PY_OUT}/navchat/${name})
endforeach()

set(stubs)
foreach(p simulator session_token agents)
  list(APPEND stubs ${NAVCHAT_PY_OUT}/navchat/v1/${p}_pb2.py ${NAVCHAT_PY_OUT}/navchat/v1/${p}_pb2_grpc.py)
endforeach()
set(protos ${NAVCHAT_PROTO_DIR}/navchat/v1/simulator.proto ${NAVCHAT_PROTO_DIR}/navchat/v1/session_token.proto
           ${NAVCHAT_PROTO_DIR}/navchat/v1/agents.proto)
set(health ${CMAKE_CURRENT_SOURCE_DIR}/proto/navchat/_health/health.proto)
add_custom_command(OUTPUT ${stubs} ${NAVCHAT_PY_OUT}/navchat/v1/__init__.py
                          ${NAVCHAT_PY_OUT}/navchat/_health/health_pb2.py ${NAVCHAT_PY_OUT}/navchat/_health/__init__.py
  COMMAND ${CMAKE_COMMAND} -E make_directory ${NAVCHAT_PY_OUT}/navchat/v1 ${NAVCHAT_PY_OUT}/navchat/_health
  COMMAND ${Protobuf_PROTOC_EXECUTABLE} -I ${NAVCHAT_PROTO_DIR} --python_out ${NAVCHAT_PY_OUT}
          --grpc_python_out ${NAVCHAT_PY_OUT} --plugin=protoc-gen-grpc_python=${NAVCHAT_GRPC_PYTHON_PLUGIN} ${protos}
  COMMAND ${Protobuf_PROTOC_EXECUTABLE} -I ${CMAKE_CURRENT_SOURCE_DIR}/proto --python_out ${NAVCHAT_PY_OUT} ${health}
  COMMAND ${CMAKE_COMMAND} -E touch ${NAVCHAT_PY_OUT}/navchat/v1/__init__.py ${NAVCHAT_PY_OUT}/navchat/_health/__init__.py
  DEPENDS ${protos} ${health} COMMENT "navchat python: stubs of proto/navchat/v1 (protoc, grpc_python_plugin)" VERBATIM)

add_custom_target(navchat_python ALL DEPENDS ${copied} ${stubs})

install(DIRECTORY ${NAVCHAT_PY_OUT}/navchat DESTINATION lib/python3/dist-packages
        PATTERN "__pycache__" EXCLUDE)
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/examples/ DESTINATION share/navchat/python-examples)

# The package's tests: /usr/bin/python3 (Debian's grpcio and protobuf) with the build tree's package.
set(NAVCHAT_PY_ENV "PYTHONPATH=${NAVCHAT_PY_OUT}")
add_test(NAME PythonPackageUnit
  COMMAND ${NAVCHAT_PYTHON} ${PROJECT_SOURCE_DIR}/tests/python_package_unit_test.py)
add_test(NAME PythonNavEnv
  COMMAND ${NAVCHAT_PYTHON} ${PROJECT_SOURCE_DIR}/tests/python_env_test.py --bin ${PROJECT_BINARY_DIR})
add_test(NAME PythonAgentsThroughCoordinator
  COMMAND ${NAVCHAT_PYTHON} ${PROJECT_SOURCE_DIR}/tests/python_agents_test.py --bin ${PROJECT_BINARY_DIR}
          --examples ${CMAKE_CURRENT_SOURCE_DIR}/examples)
add_test(NAME PythonEvalByteForByte
  COMMAND ${NAVCHAT_PYTHON} ${PROJECT_SOURCE_DIR}/tests/python_eval_test.py --bin ${PROJECT_BINARY_DIR})
set_tests_properties(PythonPackageUnit PythonNavEnv PythonAgentsThroughCoordinator PythonEvalByteForByte
  PROPERTIES ENVIRONMENT "${NAVCHAT_PY_ENV}" TIMEOUT 300)
