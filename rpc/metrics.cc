#include "rpc/metrics.h"

#include <httplib.h>

#include "absl/status/status.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "google/protobuf/descriptor.h"

namespace navchat::rpc {
namespace {

constexpr const char* kCodeNames[RpcMetrics::kCodes] = {
    "OK",        "CANCELLED",         "UNKNOWN",            "INVALID_ARGUMENT", "DEADLINE_EXCEEDED", "NOT_FOUND",
    "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION", "ABORTED",
    "OUT_OF_RANGE", "UNIMPLEMENTED", "INTERNAL", "UNAVAILABLE", "DATA_LOSS", "UNAUTHENTICATED"};

class MetricsInterceptor final : public grpc::experimental::Interceptor {
 public:
  MetricsInterceptor(RpcMetrics* metrics, int method) : metrics_(metrics), method_(method), start_(absl::Now()) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    using grpc::experimental::InterceptionHookPoints;
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_INITIAL_METADATA)) start_ = absl::Now();
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      metrics_->Record(method_, methods->GetSendStatus().error_code(), absl::Now() - start_);
    }
    methods->Proceed();
  }

 private:
  RpcMetrics* metrics_;
  int method_;
  absl::Time start_;
};

class MetricsInterceptorFactory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  explicit MetricsInterceptorFactory(RpcMetrics* metrics) : metrics_(metrics) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    const absl::string_view path = info->method();
    const int method = metrics_->MethodIndex(path.substr(path.rfind('/') + 1));
    return method < 0 ? nullptr : new MetricsInterceptor(metrics_, method);
  }

 private:
  RpcMetrics* metrics_;
};

}  // namespace

RpcMetrics::RpcMetrics(std::vector<std::string> methods) : methods_(methods.size()) {
  for (size_t k = 0; k < methods.size(); ++k) {
    index_.emplace(methods[k], static_cast<int>(k));
    methods_[k].name = std::move(methods[k]);
  }
}

absl::StatusOr<std::vector<std::string>> RpcMetrics::MethodsOf(const std::vector<std::string>& services) {
  std::vector<std::string> out;
  for (const std::string& name : services) {
    const google::protobuf::ServiceDescriptor* service =
        google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(name);
    if (service == nullptr) return absl::InvalidArgumentError(absl::StrCat("metrics: no gRPC service '", name, "'"));
    for (int m = 0; m < service->method_count(); ++m) out.push_back(service->method(m)->name());
  }
  return out;
}

int RpcMetrics::MethodIndex(absl::string_view name) const {
  auto it = index_.find(name);
  return it == index_.end() ? -1 : it->second;
}

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> RpcMetrics::Interceptor(RpcMetrics* metrics) {
  return std::make_unique<MetricsInterceptorFactory>(metrics);
}

void RpcMetrics::Record(int method, int code, absl::Duration latency) {
  Method& m = methods_[method];
  if (code < 0 || code >= kCodes) code = 2;
  m.codes[code].fetch_add(1, std::memory_order_relaxed);
  const double seconds = absl::ToDoubleSeconds(latency);
  size_t b = 0;
  while (b < kBuckets.size() && seconds > kBuckets[b]) ++b;
  m.buckets[b].fetch_add(1, std::memory_order_relaxed);
  m.sum_ns.fetch_add(static_cast<uint64_t>(absl::ToInt64Nanoseconds(latency)), std::memory_order_relaxed);
}

std::string RpcMetrics::Render() const {
  std::string out;
  absl::StrAppend(&out, "# HELP navchat_rpcs_total RPCs handled, by method and status code.\n",
                  "# TYPE navchat_rpcs_total counter\n");
  for (const Method& m : methods_) {
    for (int c = 0; c < kCodes; ++c) {
      const uint64_t n = m.codes[c].load(std::memory_order_relaxed);
      if (n == 0 && c != 0) continue;
      absl::StrAppend(&out, "navchat_rpcs_total{method=\"", m.name, "\",code=\"", kCodeNames[c], "\"} ", n, "\n");
    }
  }
  absl::StrAppend(&out, "# HELP navchat_rpc_latency_seconds Server-side RPC latency, by method.\n",
                  "# TYPE navchat_rpc_latency_seconds histogram\n");
  for (const Method& m : methods_) {
    uint64_t cumulative = 0;
    for (size_t b = 0; b <= kBuckets.size(); ++b) {
      cumulative += m.buckets[b].load(std::memory_order_relaxed);
      const std::string le = b < kBuckets.size() ? absl::StrFormat("%g", kBuckets[b]) : "+Inf";
      absl::StrAppend(&out, "navchat_rpc_latency_seconds_bucket{method=\"", m.name, "\",le=\"", le, "\"} ",
                      cumulative, "\n");
    }
    absl::StrAppend(&out, "navchat_rpc_latency_seconds_sum{method=\"", m.name, "\"} ",
                    absl::StrFormat("%.9f", m.sum_ns.load(std::memory_order_relaxed) * 1e-9), "\n",
                    "navchat_rpc_latency_seconds_count{method=\"", m.name, "\"} ", cumulative, "\n");
  }
  for (const Extra& e : extras_) {
    absl::StrAppend(&out, "# HELP ", e.name, " ", e.help, "\n# TYPE ", e.name, " ", e.type, "\n", e.name, " ",
                    absl::StrFormat("%.17g", e.value()), "\n");
  }
  for (const auto& text : texts_) absl::StrAppend(&out, text());
  return out;
}

absl::StatusOr<std::unique_ptr<MetricsHttpServer>> MetricsHttpServer::Start(const std::string& address,
                                                                             std::function<std::string()> render) {
  const size_t colon = address.rfind(':');
  int port = 0;
  if (colon == std::string::npos || !absl::SimpleAtoi(address.substr(colon + 1), &port) || port < 0 ||
      port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("metrics address '", address, "': expected HOST:PORT"));
  }
  const std::string host = address.substr(0, colon);
  auto server = std::unique_ptr<MetricsHttpServer>(new MetricsHttpServer());
  HttpFrontOptions o;
  o.name = "metrics";
  o.host = host;
  o.port = port;
  o.max_head_bytes = 8 * 1024;
  o.max_body_bytes = 1024;  // GET only
  o.max_connections = 256;
  o.workers = 2;
  o.max_waiting = 64;
  server->http_ = std::make_unique<HttpFront>(std::move(o));
  server->http_->routes().Get("/metrics", [render](const httplib::Request&, httplib::Response& res) {
    res.set_content(render(), "text/plain; version=0.0.4; charset=utf-8");
  });
  server->http_->routes().Get("/healthz", [](const httplib::Request&, httplib::Response& res) {
    res.set_content("ok\n", "text/plain");
  });
  if (absl::Status st = server->http_->Start(); !st.ok()) {
    return absl::UnavailableError(absl::StrCat("metrics: ", st.message()));
  }
  server->port_ = server->http_->port();
  return server;
}

MetricsHttpServer::~MetricsHttpServer() { http_->Stop(); }

}  // namespace navchat::rpc
