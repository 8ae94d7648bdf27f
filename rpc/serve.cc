#include "rpc/serve.h"

#include <csignal>
#include <cstdlib>
#include <iostream>
#include <thread>

#include <spdlog/spdlog.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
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

sigset_t StopSignals() {
  sigset_t s;
  sigemptyset(&s);
  sigaddset(&s, SIGTERM);
  sigaddset(&s, SIGINT);
  return s;
}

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
                                                              const std::vector<grpc::Service*>& services, int* port) {
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials = ServerCredentials(options);
  if (!credentials.ok()) return credentials.status();
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.address, *credentials, port);
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, options.reuse_port ? 1 : 0);
  builder.SetMaxReceiveMessageSize(options.max_message_bytes);
  builder.SetMaxSendMessageSize(options.max_message_bytes);
  grpc::ResourceQuota quota("navchat");
  quota.SetMaxThreads(options.max_threads);
  builder.SetResourceQuota(quota);
  for (grpc::Service* s : services) builder.RegisterService(s);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (server == nullptr || *port == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.address,
                                               " (is another process using the port?)"));
  }
  return server;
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
}

void ServeUntilSignalled(const std::function<void(absl::Duration)>& shutdown, const std::function<void()>& wait,
                         const std::string& address, int port, absl::Duration grace, const std::string& extra_json) {
  const std::string host = address.substr(0, address.rfind(':'));
  std::cout << "{\"listening\": \"" << host << ":" << port << "\"" << extra_json << "}" << std::endl;
  std::thread stopper([&] {
    const sigset_t s = StopSignals();
    int signal = 0;
    sigwait(&s, &signal);
    spdlog::info("signal {}: shutting down (in-flight calls finish, new ones are refused)", signal);
    shutdown(grace);
  });
  wait();
  stopper.join();
}

void ServeUntilSignalled(grpc::Server* server, const std::string& address, int port, absl::Duration grace,
                         const std::string& extra_json) {
  ServeUntilSignalled([server](absl::Duration g) { server->Shutdown(std::chrono::system_clock::now() + absl::ToChronoSeconds(g)); },
                      [server] { server->Wait(); }, address, port, grace, extra_json);
}

}  // namespace navchat::rpc
