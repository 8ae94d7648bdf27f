#include "rpc/serve.h"

#include <csignal>
#include <cstdlib>
#include <iostream>
#include <thread>

#include <spdlog/spdlog.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "grpcpp/support/server_interceptor.h"
#include "rpc/channel.h"

namespace navchat::rpc {
namespace {

absl::StatusOr<std::string> ReadPem(const std::string& path, absl::string_view what) {
  absl::StatusOr<std::string> text = ReadTextFile(path);
  if (!text.ok()) return absl::InvalidArgumentError(absl::StrCat(what, ": ", text.status().message()));
  if (text->find("-----BEGIN") == std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": ", path, " is not a PEM file"));
  }
  return text;
}

// A stop signal delivered to a thread that does not block it (one a library started before main, like
// OpenBLAS's pool) lands here; the stopper polls it beside sigtimedwait.
volatile std::sig_atomic_t g_stop_signal = 0;
extern "C" void OnStopSignal(int signal) { g_stop_signal = signal; }

sigset_t StopSignals() {
  sigset_t s;
  sigemptyset(&s);
  sigaddset(&s, SIGTERM);
  sigaddset(&s, SIGINT);
  return s;
}

// gRPC answers a request it cannot parse INTERNAL with an empty message (the parse error of a proto3
// message is empty) before any handler runs: a client's garbage is no server bug. This says so, naming
// the method: INVALID_ARGUMENT "<method>: the request is not a valid protobuf of its type".
class MalformedRequestInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit MalformedRequestInterceptor(grpc::experimental::ServerRpcInfo* info) : method_(info->method()) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(grpc::experimental::InterceptionHookPoints::PRE_SEND_STATUS)) {
      const grpc::Status st = methods->GetSendStatus();
      if (st.error_code() == grpc::StatusCode::INTERNAL &&
          (st.error_message().empty() || st.error_message() == "No payload")) {
        methods->ModifySendStatus(grpc::Status(
            grpc::StatusCode::INVALID_ARGUMENT,
            absl::StrCat(method_, ": the request is not a valid protobuf of its type (a malformed message)")));
      }
    }
    methods->Proceed();
  }

 private:
  std::string method_;
};

class MalformedRequestFactory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    return new MalformedRequestInterceptor(info);
  }
};

}  // namespace

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentials(const ListenOptions& o) {
  if (o.tls_cert_file.empty() && o.tls_key_file.empty()) {
    if (!o.tls_client_ca_file.empty()) {
      return absl::InvalidArgumentError("--tls-client-ca needs --tls-cert and --tls-key");
    }
    return grpc::InsecureServerCredentials();
  }
  if (o.tls_cert_file.empty() || o.tls_key_file.empty()) {
    return absl::InvalidArgumentError("TLS needs both --tls-cert and --tls-key");
  }
  absl::StatusOr<std::string> cert = ReadPem(o.tls_cert_file, "--tls-cert");
  if (!cert.ok()) return cert.status();
  absl::StatusOr<std::string> key = ReadPem(o.tls_key_file, "--tls-key");
  if (!key.ok()) return key.status();
  grpc::SslServerCredentialsOptions ssl;
  ssl.pem_key_cert_pairs.push_back({*key, *cert});
  if (!o.tls_client_ca_file.empty()) {
    absl::StatusOr<std::string> ca = ReadPem(o.tls_client_ca_file, "--tls-client-ca");
    if (!ca.ok()) return ca.status();
    ssl.pem_root_certs = *ca;
    ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(ssl);
}

absl::StatusOr<std::unique_ptr<grpc::Server>> StartGrpcServer(const ListenOptions& options,
                                                              const std::vector<grpc::Service*>& services, int* port,
                                                              RpcMetrics* intercepted) {
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials = ServerCredentials(options);
  if (!credentials.ok()) return credentials.status();
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.address, *credentials, port);
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, options.reuse_port ? 1 : 0);
  if (options.max_connection_age_seconds > 0) {
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_MS, options.max_connection_age_seconds * 1000);
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_GRACE_MS, 30 * 1000);  // calls in flight finish
  }
  builder.SetMaxReceiveMessageSize(options.max_message_bytes);
  builder.SetMaxSendMessageSize(options.max_message_bytes);
  grpc::ResourceQuota quota("navchat");
  quota.SetMaxThreads(options.max_threads);
  builder.SetResourceQuota(quota);
  for (grpc::Service* s : services) builder.RegisterService(s);
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> creators;
  creators.push_back(std::make_unique<MalformedRequestFactory>());
  if (intercepted != nullptr) creators.push_back(RpcMetrics::Interceptor(intercepted));
  builder.experimental().SetInterceptorCreators(std::move(creators));
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (server == nullptr || *port == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.address,
                                               " (is another process using the port?)"));
  }
  return server;
}

absl::StatusOr<std::unique_ptr<Serving>> Serving::Start(const ListenOptions& options,
                                                        const std::vector<grpc::Service*>& services) {
  auto out = std::unique_ptr<Serving>(new Serving());
  out->metrics_ = options.metrics;
  if (out->metrics_ == nullptr && !options.metrics_services.empty()) {
    absl::StatusOr<std::vector<std::string>> methods = RpcMetrics::MethodsOf(options.metrics_services);
    if (!methods.ok()) return methods.status();
    out->owned_metrics_ = std::make_unique<RpcMetrics>(*std::move(methods));
    out->metrics_ = out->owned_metrics_.get();
  }
  absl::StatusOr<std::unique_ptr<grpc::Server>> server =
      StartGrpcServer(options, services, &out->port_, out->owned_metrics_ ? out->metrics_ : nullptr);
  if (!server.ok()) return server.status();
  out->server_ = *std::move(server);
  if (!options.health_address.empty()) {
    ListenOptions health{.address = options.health_address, .max_message_bytes = 1 << 16, .max_threads = 4};
    absl::StatusOr<std::unique_ptr<grpc::Server>> h = StartGrpcServer(health, {}, &out->health_port_, nullptr);
    if (!h.ok()) return absl::Status(h.status().code(), absl::StrCat("--health-address: ", h.status().message()));
    out->health_ = *std::move(h);
    out->health_host_ = options.health_address.substr(0, options.health_address.rfind(':'));
  }
  if (!options.metrics_address.empty()) {
    if (out->metrics_ == nullptr) return absl::InvalidArgumentError("--metrics-address: this server counts no metrics");
    RpcMetrics* metrics = out->metrics_;
    absl::StatusOr<std::unique_ptr<MetricsHttpServer>> http =
        MetricsHttpServer::Start(options.metrics_address, [metrics] { return metrics->Render(); });
    if (!http.ok()) return http.status();
    out->metrics_http_ = *std::move(http);
    out->metrics_host_ = options.metrics_address.substr(0, options.metrics_address.rfind(':'));
  }
  return out;
}

Serving::~Serving() = default;

int Serving::metrics_port() const { return metrics_http_ ? metrics_http_->port() : 0; }

void Serving::SetServing(bool serving) {
  for (grpc::Server* s : {server_.get(), health_.get()}) {
    if (s != nullptr && s->GetHealthCheckService() != nullptr) s->GetHealthCheckService()->SetServingStatus(serving);
  }
}

void Serving::Shutdown(absl::Duration grace) {
  const auto deadline = std::chrono::system_clock::now() + absl::ToChronoNanoseconds(grace);
  server_->Shutdown(deadline);
  if (health_) health_->Shutdown(deadline);
}

void Serving::Wait() {
  server_->Wait();
  if (health_) health_->Wait();
}

std::string Serving::ListeningJson() const {
  std::string out;
  if (health_) absl::StrAppend(&out, ", \"health\": \"", health_host_, ":", health_port_, "\"");
  if (metrics_http_) absl::StrAppend(&out, ", \"metrics\": \"http://", metrics_host_, ":", metrics_port(), "/metrics\"");
  return out;
}

absl::StatusOr<std::string> BearerToken(const grpc::ServerContext* context, absl::string_view rpc, absl::string_view why) {
  const auto& md = context->client_metadata();
  auto it = md.find("authorization");
  const absl::string_view header = it == md.end() ? "" : absl::string_view(it->second.data(), it->second.size());
  if (!absl::StartsWith(header, "Bearer ") || header.size() == 7) {
    return absl::UnauthenticatedError(absl::StrCat(rpc, ": no \"authorization: Bearer <token>\": ", why));
  }
  return std::string(header.substr(7));
}

bool CheckFlagsOnly(absl::string_view program) {
  const char* v = std::getenv("NAVCHAT_CHECK_FLAGS");
  if (v == nullptr || *v == '\0' || absl::string_view(v) == "0") return false;
  std::cout << "{\"flags\": \"ok\", \"program\": \"" << program << "\"}" << std::endl;
  return true;
}

void BlockStopSignals() {
  const sigset_t s = StopSignals();
  pthread_sigmask(SIG_BLOCK, &s, nullptr);
  struct sigaction action {};
  action.sa_handler = OnStopSignal;
  sigemptyset(&action.sa_mask);
  for (int signal : {SIGTERM, SIGINT}) sigaction(signal, &action, nullptr);
}

void ServeUntilSignalled(Serving* serving, const std::string& address, const StopOptions& stop,
                         const std::string& extra_json) {
  const std::string host = address.substr(0, address.rfind(':'));
  std::cout << "{\"listening\": \"" << host << ":" << serving->port() << "\"" << serving->ListeningJson() << extra_json
            << "}" << std::endl;
  std::thread stopper([&] {
    const sigset_t s = StopSignals();
    const timespec tick{0, 100 * 1000 * 1000};
    int signal = 0;
    while (signal <= 0) {
      signal = sigtimedwait(&s, nullptr, &tick);
      if (signal <= 0 && g_stop_signal != 0) signal = g_stop_signal;
    }
    spdlog::info("signal {}: NOT_SERVING, draining {}, then stopping (in-flight calls get {})", signal,
                 absl::FormatDuration(stop.drain), absl::FormatDuration(stop.grace));
    serving->SetServing(false);
    absl::SleepFor(stop.drain);
    serving->Shutdown(stop.grace);
  });
  serving->Wait();
  stopper.join();
}

}  // namespace navchat::rpc
