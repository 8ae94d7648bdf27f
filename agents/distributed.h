// Data-parallel training on torch's own distributed engine: a c10d::TCPStore rendezvous (rank 0 serves
// it) and a c10d::ProcessGroupGloo over which gradients are all-reduced and averaged. Launched with
// torchrun's conventions: MASTER_ADDR, MASTER_PORT, RANK, WORLD_SIZE (or the same as flags).
#ifndef NAVCHAT_AGENTS_DISTRIBUTED_H_
#define NAVCHAT_AGENTS_DISTRIBUTED_H_

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "agents/models.h"

namespace navchat::agents {

struct DistributedOptions {
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  int rank = 0;
  int world_size = 1;
  std::chrono::milliseconds rendezvous_timeout = std::chrono::minutes(5);  // reaching the store, the group forming
  std::chrono::milliseconds timeout = std::chrono::minutes(30);             // every collective
};

// The environment's (torchrun's variables), each overridden by the given flag value when that is set
// (non-empty, >= 0); InvalidArgument naming the variable or flag that is malformed or out of range.
absl::StatusOr<DistributedOptions> DistributedFromEnvironment(const std::string& addr, int port, int rank, int world_size);

class DataParallel {
 public:
  // Joins the group; Unavailable naming the store's address when it cannot be reached in time.
  static absl::StatusOr<std::unique_ptr<DataParallel>> Connect(const DistributedOptions& options);
  ~DataParallel();

  int rank() const { return options_.rank; }
  int world_size() const { return options_.world_size; }
  // Sums the tensors over the ranks and divides by the world size, in place (one flat all-reduce).
  absl::Status Average(std::vector<torch::Tensor>& tensors);
  // Rank 0's values into every rank's tensors, in place.
  absl::Status Broadcast(std::vector<torch::Tensor>& tensors);

 private:
  struct Group;
  DataParallel(DistributedOptions options, std::unique_ptr<Group> group);
  DistributedOptions options_;
  std::unique_ptr<Group> group_;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_DISTRIBUTED_H_
