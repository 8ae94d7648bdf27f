// RPC counters and latency histograms in the Prometheus text format, lock-free on the hot path; a
// server interceptor that records every call of a server's services; and a small HTTP server
// (rpc/http_front.h) that serves them at /metrics.
#ifndef NAVCHAT_RPC_METRICS_H_
#define NAVCHAT_RPC_METRICS_H_

#include <array>
#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "grpcpp/support/server_interceptor.h"
#include "rpc/http_front.h"

namespace navchat::rpc {

class RpcMetrics {
 public:
  static constexpr int kCodes = 17;  // grpc::StatusCode 0..16
  // Upper bounds in seconds; +Inf is implicit.
  static constexpr std::array<double, 14> kBuckets = {1e-5,   2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3,
                                                      2.5e-3, 5e-3,   1e-2, 2.5e-2, 0.1,  1.0,  10.0};

  explicit RpcMetrics(std::vector<std::string> methods);
  // The methods of gRPC services by full name ("navchat.v1.Navigator"), from the generated descriptors;
  // InvalidArgument naming a service that is not linked in.
  static absl::StatusOr<std::vector<std::string>> MethodsOf(const std::vector<std::string>& services);
  // `method` indexes the constructor's list; codes outside 0..16 count as 2 (UNKNOWN).
  void Record(int method, int code, absl::Duration latency);
  uint64_t Count(int method, int code) const { return methods_[method].codes[code].load(); }
  // The index of a method name; -1 when not counted.
  int MethodIndex(absl::string_view name) const;

  // A gauge or counter computed at scrape time.
  struct Extra {
    std::string name;
    std::string help;
    std::string type;  // "gauge" or "counter"
    std::function<double()> value;
  };
  void AddExtra(Extra extra) { extras_.push_back(std::move(extra)); }
  // Metric families rendered at scrape time as Prometheus text (HELP, TYPE and samples; labels or
  // histograms the scalar Extra cannot hold).
  void AddText(std::function<std::string()> render) { texts_.push_back(std::move(render)); }
  std::string Render() const;

  // Records every call of the counted methods ("/pkg.Service/Method") that `metrics` (not owned)
  // knows: the status sent and the time from the request's metadata to it.
  static std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> Interceptor(RpcMetrics* metrics);

 private:
  struct Method {
    std::string name;
    std::array<std::atomic<uint64_t>, kCodes> codes{};
    std::array<std::atomic<uint64_t>, kBuckets.size() + 1> buckets{};
    std::atomic<uint64_t> sum_ns{0};
  };
  std::vector<Method> methods_;
  absl::flat_hash_map<std::string, int> index_;
  std::vector<Extra> extras_;
  std::vector<std::function<std::string()>> texts_;
};

// Serves GET /metrics (text/plain; version=0.0.4) and GET /healthz on its own thread.
class MetricsHttpServer {
 public:
  // "host:port" (port 0 picks one); Unavailable when it cannot bind.
  static absl::StatusOr<std::unique_ptr<MetricsHttpServer>> Start(const std::string& address,
                                                                  std::function<std::string()> render);
  ~MetricsHttpServer();
  int port() const { return port_; }

 private:
  MetricsHttpServer() = default;
  std::unique_ptr<HttpFront> http_;
  int port_ = 0;
};

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_METRICS_H_
