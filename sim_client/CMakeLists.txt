# navchat::sim_client — the simulator client class: one method per RPC, StatusOr results.
add_library(navchat_sim_client sim_client.cc)
add_library(navchat::sim_client ALIAS navchat_sim_client)
target_link_libraries(navchat_sim_client PUBLIC navchat::rpc navchat::proto absl::synchronization absl::flat_hash_map)
