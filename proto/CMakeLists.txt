# navchat::proto: generated C++ for proto/navchat/v1/*.proto.
add_library(navchat_proto navchat/v1/simulator.proto navchat/v1/session_token.proto navchat/v1/agents.proto)
add_library(navchat::proto ALIAS navchat_proto)
target_link_libraries(navchat_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_include_directories(navchat_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET navchat_proto LANGUAGE cpp IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})
protobuf_generate(TARGET navchat_proto LANGUAGE grpc GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=${NAVCHAT_GRPC_PLUGIN}" IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR})
