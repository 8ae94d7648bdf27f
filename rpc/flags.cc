#include "rpc/flags.h"

namespace navchat::rpc {

void AddServerFlags(CLI::App& app, ListenOptions* listen, StopFlags* stop) {
  app.add_option("--address", listen->address, "host:port to listen on")->capture_default_str();
  app.add_option("--max-message-bytes", listen->max_message_bytes)->capture_default_str();
  app.add_option("--max-threads", listen->max_threads, "bounds concurrent calls (and open streams)")
      ->capture_default_str();
  app.add_option("--tls-cert", listen->tls_cert_file, "PEM certificate chain: serve TLS only");
  app.add_option("--tls-key", listen->tls_key_file, "PEM private key of --tls-cert");
  app.add_option("--tls-client-ca", listen->tls_client_ca_file,
                 "PEM CA: mutual TLS, every client must present a certificate it signed");
  app.add_option("--max-connection-age-seconds", listen->max_connection_age_seconds,
                 "close client connections after this long (0: never), so clients re-resolve and find new replicas")
      ->capture_default_str();
  app.add_option("--health-address", listen->health_address,
                 "host:port of a plaintext port serving only grpc.health.v1.Health (for probes)");
  app.add_option("--metrics-address", listen->metrics_address, "host:port serving Prometheus /metrics over HTTP");
  app.add_option("--drain-seconds", stop->drain_seconds,
                 "on SIGTERM, report NOT_SERVING this long (balancers stop sending) before stopping")
      ->capture_default_str();
  app.add_option("--shutdown-grace-seconds", stop->grace_seconds,
                 "then, how long in-flight calls (and idle client connections) get before they are cancelled")
      ->capture_default_str();
}

void AddClientTlsFlags(CLI::App& app, ChannelOptions* tls, const std::string& prefix, const std::string& what) {
  app.add_option("--" + prefix + "tls-ca", tls->tls_ca_file, "PEM CA to trust for TLS " + what);
  app.add_option("--" + prefix + "tls-client-cert", tls->tls_cert_file,
                 "PEM client certificate to present to " + what + " (mutual TLS)");
  app.add_option("--" + prefix + "tls-client-key", tls->tls_key_file, "PEM key of --" + prefix + "tls-client-cert");
}

}  // namespace navchat::rpc
