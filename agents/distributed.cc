#include "agents/distributed.h"

#include <cstdlib>

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/match.h"

namespace navchat::agents {
namespace {

absl::Status ReadInt(const char* name, int* out) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return absl::OkStatus();
  if (!absl::SimpleAtoi(v, out)) return absl::InvalidArgumentError(absl::StrCat(name, "=", v, ": not an integer"));
  return absl::OkStatus();
}

std::string Short(const std::exception& e) { return std::string(e.what()).substr(0, 300); }

// One flat buffer for a collective over many tensors (the parameters' gradients).
torch::Tensor Flatten(const std::vector<torch::Tensor>& tensors) {
  std::vector<torch::Tensor> flat;
  for (const torch::Tensor& t : tensors) flat.push_back(t.reshape({-1}));
  return torch::cat(flat);
}

void Unflatten(const torch::Tensor& flat, std::vector<torch::Tensor>& tensors) {
  int64_t at = 0;
  for (torch::Tensor& t : tensors) {
    const int64_t n = t.numel();
    t.copy_(flat.slice(0, at, at + n).view_as(t));
    at += n;
  }
}

}  // namespace

absl::StatusOr<DistributedOptions> DistributedFromEnvironment(const std::string& addr, int port, int rank, int world_size) {
  DistributedOptions o;
  if (const char* a = std::getenv("MASTER_ADDR"); a != nullptr && *a != '\0') o.master_addr = a;
  for (auto [name, field] : {std::pair{"MASTER_PORT", &o.master_port}, std::pair{"RANK", &o.rank},
                             std::pair{"WORLD_SIZE", &o.world_size}}) {
    if (absl::Status st = ReadInt(name, field); !st.ok()) return st;
  }
  if (!addr.empty()) o.master_addr = addr;
  if (port >= 0) o.master_port = port;
  if (rank >= 0) o.rank = rank;
  if (world_size >= 0) o.world_size = world_size;
  if (o.world_size < 1) return absl::InvalidArgumentError(absl::StrCat("world size ", o.world_size, ": expected >= 1"));
  if (o.rank < 0 || o.rank >= o.world_size) {
    return absl::InvalidArgumentError(absl::StrCat("rank ", o.rank, ": expected 0..", o.world_size - 1));
  }
  if (o.master_port < 1 || o.master_port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("master port ", o.master_port, ": expected 1..65535"));
  }
  return o;
}

struct DataParallel::Group {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;
};

DataParallel::DataParallel(DistributedOptions options, std::unique_ptr<Group> group)
    : options_(std::move(options)), group_(std::move(group)) {}

DataParallel::~DataParallel() = default;

absl::StatusOr<std::unique_ptr<DataParallel>> DataParallel::Connect(const DistributedOptions& o) {
  auto group = std::make_unique<Group>();
  const std::string where = absl::StrCat(o.master_addr, ":", o.master_port);
  try {
    c10d::TCPStoreOptions store;
    store.port = static_cast<uint16_t>(o.master_port);
    store.isServer = o.rank == 0;
    store.numWorkers = static_cast<size_t>(o.world_size);
    store.waitWorkers = true;
    store.timeout = o.rendezvous_timeout;
    group->store = c10::make_intrusive<c10d::TCPStore>(o.master_addr, store);
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("rank ", o.rank, " of ", o.world_size, ": cannot reach the store at ",
                                               where, " (MASTER_ADDR, MASTER_PORT): ", Short(e)));
  }
  try {
    auto options = c10d::ProcessGroupGloo::Options::create(o.timeout);
    // Loopback ranks talk over loopback; others over GLOO_SOCKET_IFNAME's interface, or the hostname's.
    const bool loopback = o.master_addr == "localhost" || absl::StartsWith(o.master_addr, "127.");
    if (loopback) {
      options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    } else if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME"); ifname != nullptr && *ifname != '\0') {
      options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    } else {
      options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    group->group = c10::make_intrusive<c10d::ProcessGroupGloo>(group->store, o.rank, o.world_size, options);
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("rank ", o.rank, " of ", o.world_size, ": the Gloo group at ", where,
                                               " did not form: ", Short(e)));
  }
  return std::unique_ptr<DataParallel>(new DataParallel(o, std::move(group)));
}

absl::Status DataParallel::Average(std::vector<torch::Tensor>& tensors) {
  if (tensors.empty() || options_.world_size == 1) return absl::OkStatus();
  try {
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> flat = {Flatten(tensors)};
    group_->group->allreduce(flat)->wait();
    flat[0].div_(options_.world_size);
    Unflatten(flat[0], tensors);
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("rank ", options_.rank, ": all-reduce failed: ", Short(e)));
  }
  return absl::OkStatus();
}

absl::Status DataParallel::Broadcast(std::vector<torch::Tensor>& tensors) {
  if (tensors.empty() || options_.world_size == 1) return absl::OkStatus();
  try {
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> flat = {Flatten(tensors)};
    c10d::BroadcastOptions options;
    options.rootRank = 0;
    group_->group->broadcast(flat, options)->wait();
    Unflatten(flat[0], tensors);
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("rank ", options_.rank, ": broadcast failed: ", Short(e)));
  }
  return absl::OkStatus();
}

}  // namespace navchat::agents
