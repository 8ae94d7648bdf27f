// The one HTTP front of every HTTP port navchat serves (the web page, /metrics). cpp-httplib parses and
// routes requests, but it reads each connection on a pool thread and bounds neither a chunked body nor the
// time a client takes to send one: one slow client holds a thread, fifty hold the port. So a connection is
// read here first, by one epoll thread: it accepts (at most `max_connections` open), reads the request —
// TLS included — to its end within `request_deadline`, head and body each within a byte bound whatever the
// framing (Content-Length or chunked, decoded here), and answers what breaks a bound itself, at once
// (400, 408, 411, 413, 421, 431, 501, 503). Only a whole request reaches a worker, which routes it with
// httplib and answers; the connection then closes. A slow or hostile client costs a file descriptor and a
// few KiB, never a worker. docs/security.md#http has the bounds.
#ifndef NAVCHAT_RPC_HTTP_FRONT_H_
#define NAVCHAT_RPC_HTTP_FRONT_H_

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include "absl/strings/string_view.h"
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/time/time.h"

namespace httplib {
class Server;
}

namespace navchat::rpc {

struct HttpFrontOptions {
  std::string name = "http";            // in log lines
  std::string host = "127.0.0.1";
  int port = 0;                          // 0: any free port
  size_t max_head_bytes = 16 * 1024;     // request line and headers
  size_t max_body_bytes = 16 * 1024;     // the decoded body
  absl::Duration request_deadline = absl::Seconds(10);  // accept (and TLS handshake) to a whole request
  absl::Duration write_timeout = absl::Seconds(10);     // each send of the response
  int max_connections = 1024;            // open at once; beyond: 503 and closed
  int workers = 8;                       // threads that route whole requests
  int max_waiting = 256;                 // whole requests waiting for a worker; beyond: 503
  // Host header values accepted (names or addresses, lower case, the port ignored); empty: any.
  std::vector<std::string> allowed_hosts;
  std::string tls_cert_file, tls_key_file;  // PEM: HTTPS only
  std::string tls_client_ca_file;           // PEM: clients must present a certificate it signed
};

// Loopback names: what --allowed-hosts means by default.
std::vector<std::string> LoopbackHosts();

// What the front counts (the web page's and /metrics' load figures come from these).
struct HttpFrontCounters {
  std::atomic<uint64_t> accepted{0}, served{0}, refused_busy{0}, too_large{0}, timed_out{0}, bad_request{0},
      bad_host{0};
};

class HttpFront {
 public:
  explicit HttpFront(HttpFrontOptions options);
  ~HttpFront();  // Stop()
  HttpFront(const HttpFront&) = delete;
  HttpFront& operator=(const HttpFront&) = delete;

  // Register handlers here before Start (httplib's routing; exceptions answer 500 without their text).
  httplib::Server& routes();
  // Binds and serves in the background: Unavailable naming the address when it cannot listen;
  // InvalidArgument naming the TLS file that cannot be used.
  absl::Status Start();
  // Stops accepting, closes connections not yet routed (requests waiting for a worker included) and joins
  // the workers (a handler in progress finishes).
  void Stop();
  int port() const;
  const HttpFrontCounters& counters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// ---- The parsers the front runs on untrusted bytes (unit-tested and fuzzed on their own) ----

struct HttpHead {
  std::string method, target, version;
  std::vector<std::pair<std::string, std::string>> headers;  // names lower-cased, values trimmed
  // The first value of `name` (lower case); null when absent.
  const std::string* Find(absl::string_view name) const;
};

// An error the front answers itself: the HTTP status and a line naming what was wrong.
struct HttpRefusal {
  int status = 400;
  std::string message;
};

// Parses a request head (everything before the blank line, without it). Refuses a malformed request line
// or header, a version other than HTTP/1.0 or 1.1, a missing Host on 1.1, obsolete line folding.
absl::Status ParseHttpHead(absl::string_view head, HttpHead* out, HttpRefusal* refusal);

// How the body is framed, from the head: Content-Length or chunked (both, or a transfer coding other than
// chunked, is refused; a POST/PUT/PATCH with neither is 411; a length over `max_body` is 413 before any
// of the body is read).
struct HttpFraming {
  bool chunked = false;
  size_t content_length = 0;
  bool expect_continue = false;
};
absl::Status HttpFramingOf(const HttpHead& head, size_t max_body, HttpFraming* out, HttpRefusal* refusal);

// Decodes a chunked body from `raw` (the bytes after the head), resuming where `state` left off, so bytes
// arriving a few at a time cost their own length, not the body's. kMore: not all there yet (call again
// with more of `raw`, the same state); kDone: `state.body` holds it and `state.pos` the bytes it took
// (trailers included); kTooLarge: it decodes to more than `max_body` (found as soon as a chunk size says
// so); kBad: malformed.
enum class ChunkedResult { kMore, kDone, kTooLarge, kBad };
struct ChunkedState {
  size_t pos = 0;        // bytes of `raw` consumed: whole chunks (and trailer lines) only
  std::string body;      // decoded so far
  bool trailers = false; // the last chunk was read; trailer lines follow
  int trailer_lines = 0;
};
ChunkedResult DecodeChunked(absl::string_view raw, size_t max_body, ChunkedState* state);
// All at once: `body` and `*used` as above.
ChunkedResult DecodeChunked(absl::string_view raw, size_t max_body, std::string* body, size_t* used);

// True when `host_header` (a Host value, port optional, IPv6 in brackets) names one of `allowed`.
bool HostAllowed(absl::string_view host_header, const std::vector<std::string>& allowed);

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_HTTP_FRONT_H_
