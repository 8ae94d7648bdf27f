#include "rpc/http_front.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/epoll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <deque>
#include <fstream>
#include <thread>
#include <unordered_map>

#include <openssl/err.h>
#include <openssl/ssl.h>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/synchronization/mutex.h"
#include "nlohmann/json.hpp"
#include "spdlog/spdlog.h"
// Last: <resolv.h>, which httplib includes, defines _res, a name Eigen uses.
#include <httplib.h>

namespace navchat::rpc {

// ---- Parsers ----

const std::string* HttpHead::Find(absl::string_view name) const {
  for (const auto& [k, v] : headers) {
    if (k == name) return &v;
  }
  return nullptr;
}

namespace {

bool IsToken(absl::string_view s) {
  if (s.empty()) return false;
  for (unsigned char c : s) {
    if (c <= 0x20 || c >= 0x7f || std::strchr("()<>@,;:\\\"/[]?={}", c) != nullptr) return false;
  }
  return true;
}

absl::Status Refuse(HttpRefusal* refusal, int status, std::string message) {
  if (refusal != nullptr) *refusal = {status, message};
  return absl::InvalidArgumentError(message);
}

}  // namespace

absl::Status ParseHttpHead(absl::string_view head, HttpHead* out, HttpRefusal* refusal) {
  *out = HttpHead{};
  std::vector<absl::string_view> lines = absl::StrSplit(head, "\r\n");
  if (lines.empty() || lines[0].empty()) return Refuse(refusal, 400, "request line: empty");
  std::vector<absl::string_view> parts = absl::StrSplit(lines[0], ' ');
  if (parts.size() != 3 || !IsToken(parts[0]) || parts[1].empty()) {
    return Refuse(refusal, 400, "request line: not METHOD TARGET HTTP/1.x");
  }
  for (unsigned char c : parts[1]) {
    if (c <= 0x20 || c >= 0x7f) return Refuse(refusal, 400, "request target: a control, space or non-ASCII byte");
  }
  if (parts[2] != "HTTP/1.1" && parts[2] != "HTTP/1.0") return Refuse(refusal, 505, "version: HTTP/1.0 or HTTP/1.1");
  out->method = std::string(parts[0]);
  out->target = std::string(parts[1]);
  out->version = std::string(parts[2]);
  for (size_t i = 1; i < lines.size(); ++i) {
    absl::string_view line = lines[i];
    if (line.empty()) return Refuse(refusal, 400, "headers: an empty line inside the head");
    if (line[0] == ' ' || line[0] == '\t') return Refuse(refusal, 400, "headers: obsolete line folding");
    const size_t colon = line.find(':');
    if (colon == absl::string_view::npos || !IsToken(line.substr(0, colon))) {
      return Refuse(refusal, 400, absl::StrCat("headers: line ", i + 1, " is not NAME: VALUE"));
    }
    absl::string_view value = absl::StripAsciiWhitespace(line.substr(colon + 1));
    for (unsigned char c : value) {
      if ((c < 0x20 && c != '\t') || c == 0x7f) return Refuse(refusal, 400, absl::StrCat("headers: a control byte in line ", i + 1));
    }
    out->headers.emplace_back(absl::AsciiStrToLower(line.substr(0, colon)), std::string(value));
  }
  int hosts = 0;
  for (const auto& [k, v] : out->headers) hosts += k == "host" ? 1 : 0;
  if (hosts > 1) return Refuse(refusal, 400, "Host: given twice");
  if (out->version == "HTTP/1.1" && hosts == 0) return Refuse(refusal, 400, "Host: missing");
  return absl::OkStatus();
}

absl::Status HttpFramingOf(const HttpHead& head, size_t max_body, HttpFraming* out, HttpRefusal* refusal) {
  *out = HttpFraming{};
  int lengths = 0, codings = 0;
  std::string length, coding;
  for (const auto& [k, v] : head.headers) {
    if (k == "content-length") ++lengths, length = v;
    if (k == "transfer-encoding") ++codings, coding = absl::AsciiStrToLower(v);
    if (k == "expect") {
      if (absl::AsciiStrToLower(v) != "100-continue") return Refuse(refusal, 417, "Expect: only 100-continue");
      out->expect_continue = true;
    }
  }
  if (lengths > 0 && codings > 0) return Refuse(refusal, 400, "Content-Length and Transfer-Encoding: both given");
  if (codings > 1 || (codings == 1 && coding != "chunked")) {
    return Refuse(refusal, 501, "Transfer-Encoding: only chunked");
  }
  if (codings == 1) {
    out->chunked = true;
    return absl::OkStatus();
  }
  if (lengths > 1) return Refuse(refusal, 400, "Content-Length: given twice");
  if (lengths == 1) {
    uint64_t n = 0;
    if (length.empty() || length.size() > 19 || !std::all_of(length.begin(), length.end(), absl::ascii_isdigit) ||
        !absl::SimpleAtoi(length, &n)) {
      return Refuse(refusal, 400, "Content-Length: not a number");
    }
    if (n > max_body) return Refuse(refusal, 413, absl::StrCat("body: ", n, " bytes, at most ", max_body));
    out->content_length = static_cast<size_t>(n);
    return absl::OkStatus();
  }
  if (head.method == "POST" || head.method == "PUT" || head.method == "PATCH") {
    return Refuse(refusal, 411, "Content-Length: needed (or Transfer-Encoding: chunked)");
  }
  return absl::OkStatus();
}

ChunkedResult DecodeChunked(absl::string_view raw, size_t max_body, ChunkedState* st) {
  while (!st->trailers) {
    const size_t eol = raw.find("\r\n", st->pos);
    if (eol == absl::string_view::npos) return raw.size() - st->pos > 64 ? ChunkedResult::kBad : ChunkedResult::kMore;
    absl::string_view line = raw.substr(st->pos, eol - st->pos);
    line = line.substr(0, line.find(';'));  // chunk extensions are ignored
    line = absl::StripTrailingAsciiWhitespace(line);
    if (line.empty() || line.size() > 16) return ChunkedResult::kBad;
    uint64_t size = 0;
    for (char c : line) {
      if (!absl::ascii_isxdigit(static_cast<unsigned char>(c))) return ChunkedResult::kBad;
      size = size * 16 + (absl::ascii_isdigit(static_cast<unsigned char>(c)) ? c - '0' : (absl::ascii_tolower(c) - 'a' + 10));
    }
    if (size > max_body || st->body.size() + size > max_body) return ChunkedResult::kTooLarge;
    const size_t data = eol + 2;
    if (size == 0) {
      st->pos = data;
      st->trailers = true;
      break;
    }
    if (raw.size() < data + size + 2) return ChunkedResult::kMore;  // the chunk is not all there: O(1) to check
    if (raw.substr(data + size, 2) != "\r\n") return ChunkedResult::kBad;
    const absl::string_view piece = raw.substr(data, size);
    st->body.append(piece.data(), piece.size());
    st->pos = data + size + 2;
  }
  // Trailers, up to the blank line.
  for (;;) {
    const size_t eol = raw.find("\r\n", st->pos);
    if (eol == absl::string_view::npos) return raw.size() - st->pos > 1024 ? ChunkedResult::kBad : ChunkedResult::kMore;
    if (++st->trailer_lines > 17) return ChunkedResult::kBad;
    const bool blank = eol == st->pos;
    st->pos = eol + 2;
    if (blank) return ChunkedResult::kDone;
  }
}

ChunkedResult DecodeChunked(absl::string_view raw, size_t max_body, std::string* body, size_t* used) {
  ChunkedState st;
  const ChunkedResult r = DecodeChunked(raw, max_body, &st);
  *body = std::move(st.body);
  if (r == ChunkedResult::kDone) *used = st.pos;
  return r;
}

std::vector<std::string> LoopbackHosts() { return {"localhost", "127.0.0.1", "::1", "[::1]"}; }

bool HostAllowed(absl::string_view host_header, const std::vector<std::string>& allowed) {
  absl::string_view name = host_header;
  if (!name.empty() && name[0] == '[') {
    const size_t close = name.find(']');
    if (close == absl::string_view::npos) return false;
    absl::string_view rest = name.substr(close + 1);
    if (!rest.empty() && rest[0] != ':') return false;
    name = name.substr(0, close + 1);
  } else if (const size_t colon = name.rfind(':'); colon != absl::string_view::npos) {
    if (name.find(':') != colon) return false;  // an IPv6 address outside brackets
    name = name.substr(0, colon);
  }
  const std::string lower = absl::AsciiStrToLower(absl::StripSuffix(name, "."));
  for (const std::string& a : allowed) {
    if (lower == a) return true;
    if (lower == absl::StrCat("[", a, "]")) return true;
  }
  return false;
}

// ---- The front ----

namespace {

const char* Reason(int status) {
  switch (status) {
    case 400: return "Bad Request";
    case 408: return "Request Timeout";
    case 411: return "Length Required";
    case 413: return "Payload Too Large";
    case 417: return "Expectation Failed";
    case 421: return "Misdirected Request";
    case 431: return "Request Header Fields Too Large";
    case 501: return "Not Implemented";
    case 503: return "Service Unavailable";
    case 505: return "HTTP Version Not Supported";
    default: return "Error";
  }
}

// Headers on every response the front writes, and (as httplib's defaults) on every routed one.
constexpr std::pair<const char*, const char*> kSecurityHeaders[] = {
    {"X-Content-Type-Options", "nosniff"}, {"X-Frame-Options", "DENY"}, {"Referrer-Policy", "no-referrer"}};

std::string CannedResponse(int status, const std::string& message) {
  // The message may quote the request (a Host value): invalid UTF-8 is replaced, never thrown.
  const std::string body = nlohmann::json{{"error", message}}.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  std::string out = absl::StrCat("HTTP/1.1 ", status, " ", Reason(status), "\r\nContent-Type: application/json\r\n",
                                 "Content-Length: ", body.size(), "\r\nConnection: close\r\nCache-Control: no-store\r\n");
  for (const auto& [k, v] : kSecurityHeaders) absl::StrAppend(&out, k, ": ", v, "\r\n");
  absl::StrAppend(&out, "\r\n", body);
  return out;
}

// httplib's routing, reachable with a request already read: process_request is protected.
class Router final : public httplib::Server {
 public:
  bool Handle(httplib::Stream& stream) {
    bool closed = false;
    return process_request(stream, /*close_connection=*/true, closed, nullptr);
  }
};

// A whole request in memory; the response goes to the socket (or TLS) as httplib writes it.
class BufferedStream final : public httplib::Stream {
 public:
  BufferedStream(int fd, SSL* ssl, std::string request) : fd_(fd), ssl_(ssl), in_(std::move(request)) {}
  bool is_readable() const override { return pos_ < in_.size(); }
  bool is_writable() const override { return !failed_; }
  ssize_t read(char* ptr, size_t size) override {
    const size_t n = std::min(size, in_.size() - pos_);
    std::memcpy(ptr, in_.data() + pos_, n);
    pos_ += n;
    return static_cast<ssize_t>(n);
  }
  ssize_t write(const char* ptr, size_t size) override {
    size_t done = 0;
    while (done < size && !failed_) {
      const ssize_t n = ssl_ != nullptr ? SSL_write(ssl_, ptr + done, static_cast<int>(std::min<size_t>(size - done, 1 << 20)))
                                        : ::send(fd_, ptr + done, size - done, MSG_NOSIGNAL);
      if (n <= 0) {
        if (ssl_ == nullptr && n < 0 && errno == EINTR) continue;
        failed_ = true;
        return -1;
      }
      done += static_cast<size_t>(n);
    }
    return static_cast<ssize_t>(done);
  }
  void get_remote_ip_and_port(std::string& ip, int& port) const override { Address(true, ip, port); }
  void get_local_ip_and_port(std::string& ip, int& port) const override { Address(false, ip, port); }
  socket_t socket() const override { return fd_; }

 private:
  void Address(bool peer, std::string& ip, int& port) const {
    sockaddr_storage addr{};
    socklen_t len = sizeof(addr);
    const int rc = peer ? getpeername(fd_, reinterpret_cast<sockaddr*>(&addr), &len)
                        : getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    char host[NI_MAXHOST], serv[NI_MAXSERV];
    if (rc == 0 && getnameinfo(reinterpret_cast<sockaddr*>(&addr), len, host, sizeof(host), serv, sizeof(serv),
                               NI_NUMERICHOST | NI_NUMERICSERV) == 0) {
      ip = host;
      port = std::atoi(serv);
    }
  }
  int fd_;
  SSL* ssl_;
  std::string in_;
  size_t pos_ = 0;
  bool failed_ = false;
};

}  // namespace

struct HttpFront::Impl {
  HttpFrontOptions o;
  Router router;
  HttpFrontCounters counters;
  SSL_CTX* tls = nullptr;
  int listen_fd = -1, epoll_fd = -1, wake_fd = -1;
  int port = 0;
  std::thread front;
  std::vector<std::thread> workers;
  std::atomic<bool> stopping{false};
  std::atomic<int> open{0};  // connections open (in the front or at a worker)

  enum class Phase { kHead, kBody, kLinger };
  struct Conn {
    int fd = -1;
    SSL* ssl = nullptr;
    Phase phase = Phase::kHead;
    std::string in;
    size_t head_end = 0;  // bytes of the head, its blank line included
    HttpHead head;
    HttpFraming framing;
    ChunkedState chunked;
    absl::Time deadline;
    size_t drained = 0;
  };
  std::unordered_map<int, Conn> conns;  // the front thread's only

  struct Job {
    int fd;
    SSL* ssl;
    std::string request;
  };
  absl::Mutex mu;
  std::deque<Job> jobs ABSL_GUARDED_BY(mu);
  bool done ABSL_GUARDED_BY(mu) = false;

  ~Impl() {
    if (tls != nullptr) SSL_CTX_free(tls);
  }

  absl::Status InitTls() {
    if (o.tls_cert_file.empty() != o.tls_key_file.empty()) {
      return absl::InvalidArgumentError("HTTPS needs both --tls-cert and --tls-key");
    }
    if (o.tls_cert_file.empty()) {
      if (!o.tls_client_ca_file.empty()) return absl::InvalidArgumentError("--tls-client-ca needs --tls-cert and --tls-key");
      return absl::OkStatus();
    }
    for (const auto& [flag, file] : {std::pair{"--tls-cert", &o.tls_cert_file}, std::pair{"--tls-key", &o.tls_key_file},
                                     std::pair{"--tls-client-ca", &o.tls_client_ca_file}}) {
      if (!file->empty() && !std::ifstream(*file).good()) {
        return absl::InvalidArgumentError(absl::StrCat(flag, ": cannot read ", *file));
      }
    }
    tls = SSL_CTX_new(TLS_server_method());
    SSL_CTX_set_min_proto_version(tls, TLS1_2_VERSION);
    SSL_CTX_set_options(tls, SSL_OP_NO_COMPRESSION | SSL_OP_NO_RENEGOTIATION);
    if (SSL_CTX_use_certificate_chain_file(tls, o.tls_cert_file.c_str()) != 1 ||
        SSL_CTX_use_PrivateKey_file(tls, o.tls_key_file.c_str(), SSL_FILETYPE_PEM) != 1 ||
        SSL_CTX_check_private_key(tls) != 1) {
      ERR_clear_error();
      return absl::InvalidArgumentError(absl::StrCat("--tls-cert/--tls-key: ", o.tls_cert_file,
                                                     " and its key are not a usable PEM certificate and key"));
    }
    if (!o.tls_client_ca_file.empty()) {
      if (SSL_CTX_load_verify_locations(tls, o.tls_client_ca_file.c_str(), nullptr) != 1) {
        ERR_clear_error();
        return absl::InvalidArgumentError(absl::StrCat("--tls-client-ca: ", o.tls_client_ca_file, " is not a PEM CA"));
      }
      SSL_CTX_set_verify(tls, SSL_VERIFY_PEER | SSL_VERIFY_FAIL_IF_NO_PEER_CERT, nullptr);
    }
    return absl::OkStatus();
  }

  absl::Status Listen() {
    addrinfo hints{}, *res = nullptr;
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
    const std::string port_text = std::to_string(o.port);
    const std::string where = absl::StrCat(o.host, ":", o.port);
    if (getaddrinfo(o.host.empty() ? nullptr : o.host.c_str(), port_text.c_str(), &hints, &res) != 0 || res == nullptr) {
      return absl::UnavailableError(absl::StrCat(where, ": not an address to listen on"));
    }
    for (addrinfo* a = res; a != nullptr && listen_fd < 0; a = a->ai_next) {
      const int fd = ::socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol);
      if (fd < 0) continue;
      const int yes = 1;
      setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
      if (::bind(fd, a->ai_addr, a->ai_addrlen) == 0 && ::listen(fd, 1024) == 0) {
        listen_fd = fd;
      } else {
        ::close(fd);
      }
    }
    freeaddrinfo(res);
    if (listen_fd < 0) return absl::UnavailableError(absl::StrCat(where, ": cannot listen there (in use?)"));
    sockaddr_storage addr{};
    socklen_t len = sizeof(addr);
    getsockname(listen_fd, reinterpret_cast<sockaddr*>(&addr), &len);
    port = ntohs(addr.ss_family == AF_INET6 ? reinterpret_cast<sockaddr_in6*>(&addr)->sin6_port
                                            : reinterpret_cast<sockaddr_in*>(&addr)->sin_port);
    epoll_fd = epoll_create1(EPOLL_CLOEXEC);
    wake_fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = listen_fd;
    epoll_ctl(epoll_fd, EPOLL_CTL_ADD, listen_fd, &ev);
    ev.data.fd = wake_fd;
    epoll_ctl(epoll_fd, EPOLL_CTL_ADD, wake_fd, &ev);
    return absl::OkStatus();
  }

  // ---- The front thread ----

  void Run() {
    epoll_event events[128];
    while (!stopping.load()) {
      const int n = epoll_wait(epoll_fd, events, 128, 100);
      for (int i = 0; i < n; ++i) {
        const int fd = events[i].data.fd;
        if (fd == wake_fd) continue;
        try {
          if (fd == listen_fd) {
            Accept();
            continue;
          }
          auto it = conns.find(fd);
          if (it != conns.end()) Readable(it->second);
        } catch (const std::exception& e) {  // a bug must cost one connection, never the port
          spdlog::error("{}: {}", o.name, e.what());
          auto it = conns.find(fd);
          if (it != conns.end()) Drop(it->second);
        }
      }
      if (accept_paused && absl::Now() >= accept_resume) SetAccepting(true);
      Expire();
    }
    for (auto& [fd, c] : conns) Close(c);
    conns.clear();
  }

  // Out of descriptors, the listening socket stays readable: accepting pauses 100 ms instead of spinning.
  bool accept_paused = false;
  absl::Time accept_resume;
  void SetAccepting(bool on) {
    epoll_event ev{};
    ev.events = on ? EPOLLIN : 0;
    ev.data.fd = listen_fd;
    epoll_ctl(epoll_fd, EPOLL_CTL_MOD, listen_fd, &ev);
    accept_paused = !on;
    accept_resume = absl::Now() + absl::Milliseconds(100);
  }

  void Accept() {
    for (;;) {
      const int fd = accept4(listen_fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) {
        if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM) SetAccepting(false);
        return;  // EAGAIN: all accepted
      }
      counters.accepted.fetch_add(1);
      const int one = 1;
      setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
      Conn c;
      c.fd = fd;
      c.deadline = absl::Now() + o.request_deadline;
      open.fetch_add(1);
      if (open.load() > o.max_connections) {
        counters.refused_busy.fetch_add(1);
        const std::string r = CannedResponse(503, absl::StrCat("busy: ", o.max_connections, " connections are open"));
        if (tls == nullptr) (void)::send(fd, r.data(), r.size(), MSG_NOSIGNAL);  // a TLS client sees the close
        ::close(fd);
        open.fetch_sub(1);
        continue;
      }
      if (tls != nullptr) {
        c.ssl = SSL_new(tls);
        SSL_set_fd(c.ssl, fd);
        SSL_set_accept_state(c.ssl);
      }
      epoll_event ev{};
      ev.events = EPOLLIN | EPOLLRDHUP;
      ev.data.fd = fd;
      epoll_ctl(epoll_fd, EPOLL_CTL_ADD, fd, &ev);
      conns.emplace(fd, std::move(c));
    }
  }

  // Reads what is there; false when the peer closed or failed.
  bool ReadAvailable(Conn& c, bool* want_write) {
    char buf[16 * 1024];
    for (;;) {
      ssize_t n;
      if (c.ssl != nullptr) {
        ERR_clear_error();  // SSL_get_error reads the thread's queue: nothing of another connection's
        const int r = SSL_read(c.ssl, buf, sizeof(buf));
        if (r <= 0) {
          const int e = SSL_get_error(c.ssl, r);
          ERR_clear_error();
          if (e == SSL_ERROR_WANT_READ) return true;
          if (e == SSL_ERROR_WANT_WRITE) {
            *want_write = true;
            return true;
          }
          return false;
        }
        n = r;
      } else {
        n = ::recv(c.fd, buf, sizeof(buf), 0);
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return true;
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return false;
      }
      if (c.phase == Phase::kLinger) {
        c.drained += static_cast<size_t>(n);
        if (c.drained > 256 * 1024) return false;
        continue;
      }
      c.in.append(buf, static_cast<size_t>(n));
      // Never hold more than a bounded request's worth: the head, the body and chunk framing.
      if (c.in.size() > o.max_head_bytes + 2 * o.max_body_bytes + 4096) return true;
    }
  }

  void Readable(Conn& c) {
    bool want_write = false;
    const bool alive = ReadAvailable(c, &want_write);
    if (c.phase == Phase::kLinger) {
      if (!alive) Drop(c);
      return;
    }
    if (!Advance(c)) return;  // answered, handed off or dropped
    if (!alive) return Drop(c);
    epoll_event ev{};
    ev.events = EPOLLIN | EPOLLRDHUP | (want_write ? EPOLLOUT : 0);
    ev.data.fd = c.fd;
    epoll_ctl(epoll_fd, EPOLL_CTL_MOD, c.fd, &ev);
  }

  // Moves a request on with the bytes it has; false when the connection left the front.
  bool Advance(Conn& c) {
    HttpRefusal refusal;
    if (c.phase == Phase::kHead) {
      const size_t end = c.in.find("\r\n\r\n");
      if (end == std::string::npos) {
        if (c.in.size() > o.max_head_bytes) return Answer(c, 431, absl::StrCat("head: more than ", o.max_head_bytes, " bytes"));
        return true;
      }
      if (end > o.max_head_bytes) return Answer(c, 431, absl::StrCat("head: more than ", o.max_head_bytes, " bytes"));
      if (!ParseHttpHead(absl::string_view(c.in).substr(0, end), &c.head, &refusal).ok() ||
          !HttpFramingOf(c.head, o.max_body_bytes, &c.framing, &refusal).ok()) {
        if (refusal.status == 413) counters.too_large.fetch_add(1);
        return Answer(c, refusal.status, refusal.message);
      }
      if (!o.allowed_hosts.empty()) {
        const std::string* host = c.head.Find("host");
        if (host == nullptr || !HostAllowed(*host, o.allowed_hosts)) {
          counters.bad_host.fetch_add(1);
          return Answer(c, 421, absl::StrCat("Host: '", host == nullptr ? "" : *host,
                                             "' is not one this server answers to (--allowed-hosts)"));
        }
      }
      c.head_end = end + 4;
      c.phase = Phase::kBody;
      if (c.framing.expect_continue) {
        static constexpr char kContinue[] = "HTTP/1.1 100 Continue\r\n\r\n";
        if (!Send(c, kContinue)) {
          Drop(c);
          return false;
        }
      }
    }
    absl::string_view rest = absl::string_view(c.in).substr(c.head_end);
    std::string body;
    if (c.framing.chunked) {
      switch (DecodeChunked(rest, o.max_body_bytes, &c.chunked)) {
        case ChunkedResult::kMore:
          if (c.in.size() > o.max_head_bytes + 2 * o.max_body_bytes + 4096) {
            counters.too_large.fetch_add(1);
            return Answer(c, 413, absl::StrCat("body: chunk framing beyond ", o.max_body_bytes, " bytes"));
          }
          return true;
        case ChunkedResult::kTooLarge:
          counters.too_large.fetch_add(1);
          return Answer(c, 413, absl::StrCat("body: more than ", o.max_body_bytes, " bytes (chunked)"));
        case ChunkedResult::kBad:
          return Answer(c, 400, "body: malformed chunked encoding");
        case ChunkedResult::kDone:
          body = std::move(c.chunked.body);
          break;
      }
    } else {
      if (rest.size() < c.framing.content_length) return true;
      body = std::string(rest.substr(0, c.framing.content_length));
    }
    // The request as httplib will read it: its own framing, no hop-by-hop headers.
    std::string request = absl::StrCat(c.head.method, " ", c.head.target, " ", c.head.version, "\r\n");
    for (const auto& [k, v] : c.head.headers) {
      if (k == "content-length" || k == "transfer-encoding" || k == "expect" || k == "connection" || k == "keep-alive") continue;
      absl::StrAppend(&request, k, ": ", v, "\r\n");
    }
    absl::StrAppend(&request, "Connection: close\r\n");
    if (c.framing.chunked || c.head.Find("content-length") != nullptr) {
      absl::StrAppend(&request, "Content-Length: ", body.size(), "\r\n");
    }
    absl::StrAppend(&request, "\r\n", body);
    Handoff(c, std::move(request));
    return false;
  }

  bool Send(Conn& c, absl::string_view bytes) {
    if (c.ssl != nullptr) {
      const bool whole = SSL_write(c.ssl, bytes.data(), static_cast<int>(bytes.size())) == static_cast<int>(bytes.size());
      ERR_clear_error();
      return whole;
    }
    return ::send(c.fd, bytes.data(), bytes.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(bytes.size());
  }

  // Answers from the front and lingers: the client reads the answer before the connection closes
  // (closing with unread bytes would reset it).
  bool Answer(Conn& c, int status, const std::string& message) {
    if (status == 400 || status == 411 || status == 417 || status == 431 || status == 501 || status == 505) {
      counters.bad_request.fetch_add(1);
    }
    Send(c, CannedResponse(status, message));
    if (c.ssl != nullptr) {
      SSL_shutdown(c.ssl);
      ERR_clear_error();
    }
    ::shutdown(c.fd, SHUT_WR);
    // Reading only from now on (a write-shut socket is always writable: EPOLLOUT would spin).
    epoll_event ev{};
    ev.events = EPOLLIN | EPOLLRDHUP;
    ev.data.fd = c.fd;
    epoll_ctl(epoll_fd, EPOLL_CTL_MOD, c.fd, &ev);
    c.phase = Phase::kLinger;
    c.in.clear();
    c.in.shrink_to_fit();
    c.deadline = absl::Now() + absl::Seconds(1);
    return false;
  }

  void Expire() {
    const absl::Time now = absl::Now();
    std::vector<int> expired;
    for (auto& [fd, c] : conns) {
      if (c.deadline <= now) expired.push_back(fd);
    }
    for (int fd : expired) {
      Conn& c = conns.at(fd);
      if (c.phase == Phase::kLinger || (c.phase == Phase::kHead && c.in.empty())) {
        Drop(c);  // a connection that never sent a byte (a browser's preconnect) closes without an answer
      } else {
        counters.timed_out.fetch_add(1);
        Answer(c, 408, absl::StrCat("request: not complete within ", absl::FormatDuration(o.request_deadline)));
      }
    }
  }

  void Close(Conn& c) {
    if (c.ssl != nullptr) SSL_free(c.ssl);
    ::close(c.fd);
    open.fetch_sub(1);
  }
  void Drop(Conn& c) {
    epoll_ctl(epoll_fd, EPOLL_CTL_DEL, c.fd, nullptr);
    const int fd = c.fd;
    Close(c);
    conns.erase(fd);
  }

  void Handoff(Conn& c, std::string request) {
    epoll_ctl(epoll_fd, EPOLL_CTL_DEL, c.fd, nullptr);
    Job job{c.fd, c.ssl, std::move(request)};
    bool queued = false;
    {
      absl::MutexLock lock(&mu);
      if (static_cast<int>(jobs.size()) < o.max_waiting) {
        jobs.push_back(std::move(job));
        queued = true;
      }
    }
    if (!queued) {
      counters.refused_busy.fetch_add(1);
      epoll_event ev{};
      ev.events = EPOLLIN | EPOLLRDHUP;
      ev.data.fd = c.fd;
      epoll_ctl(epoll_fd, EPOLL_CTL_ADD, c.fd, &ev);
      Answer(c, 503, absl::StrCat("busy: ", o.max_waiting, " requests are waiting"));
      return;
    }
    conns.erase(c.fd);  // the worker owns the descriptor now
  }

  // ---- Workers ----

  void Work() {
    for (;;) {
      Job job;
      {
        absl::MutexLock lock(&mu);
        auto ready = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu) { return done || !jobs.empty(); };
        mu.Await(absl::Condition(&ready));
        if (done) return;  // Stop(): what still waits is closed there
        job = std::move(jobs.front());
        jobs.pop_front();
      }
      const int flags = fcntl(job.fd, F_GETFL);
      fcntl(job.fd, F_SETFL, flags & ~O_NONBLOCK);
      timeval tv{};
      tv.tv_sec = absl::ToInt64Seconds(o.write_timeout);
      setsockopt(job.fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof(tv));
      {
        BufferedStream stream(job.fd, job.ssl, std::move(job.request));
        router.Handle(stream);
      }
      counters.served.fetch_add(1);
      if (job.ssl != nullptr) {
        SSL_shutdown(job.ssl);
        SSL_free(job.ssl);
      }
      ::shutdown(job.fd, SHUT_WR);
      // Bytes the client sent beyond its request (pipelined) would turn the close into a reset that can
      // lose the response: read what is there first.
      fcntl(job.fd, F_SETFL, flags | O_NONBLOCK);
      char sink[4096];
      for (int k = 0; k < 16 && ::recv(job.fd, sink, sizeof(sink), 0) > 0; ++k) {
      }
      ::close(job.fd);
      open.fetch_sub(1);
    }
  }
};

HttpFront::HttpFront(HttpFrontOptions options) : impl_(std::make_unique<Impl>()) {
  impl_->o = std::move(options);
  httplib::Server& r = impl_->router;
  httplib::Headers defaults;
  for (const auto& [k, v] : kSecurityHeaders) defaults.emplace(k, v);
  r.set_default_headers(std::move(defaults));
  r.set_payload_max_length(impl_->o.max_body_bytes);
  const std::string name = impl_->o.name;
  r.set_exception_handler([name](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
    std::string what = "unknown";
    try {
      std::rethrow_exception(ep);
    } catch (const std::exception& e) {
      what = e.what();
    } catch (...) {
    }
    spdlog::error("{}: {} {}: {}", name, req.method, req.path, what);
    res.status = 500;
    res.set_content(nlohmann::json{{"error", "internal error (logged by the server)"}}.dump(), "application/json");
  });
}

HttpFront::~HttpFront() { Stop(); }

httplib::Server& HttpFront::routes() { return impl_->router; }

absl::Status HttpFront::Start() {
  Impl& i = *impl_;
  if (absl::Status st = i.InitTls(); !st.ok()) return st;
  if (absl::Status st = i.Listen(); !st.ok()) return st;
  for (int w = 0; w < std::max(1, i.o.workers); ++w) i.workers.emplace_back([&i] { i.Work(); });
  i.front = std::thread([&i] { i.Run(); });
  return absl::OkStatus();
}

void HttpFront::Stop() {
  Impl& i = *impl_;
  if (i.stopping.exchange(true)) return;
  if (i.wake_fd >= 0) {
    const uint64_t one = 1;
    (void)::write(i.wake_fd, &one, sizeof(one));
  }
  if (i.front.joinable()) i.front.join();
  {
    absl::MutexLock lock(&i.mu);
    i.done = true;
  }
  for (std::thread& t : i.workers) t.join();
  i.workers.clear();
  {
    absl::MutexLock lock(&i.mu);
    for (Impl::Job& job : i.jobs) {
      if (job.ssl != nullptr) SSL_free(job.ssl);
      ::close(job.fd);
    }
    i.jobs.clear();
  }
  for (int fd : {i.listen_fd, i.epoll_fd, i.wake_fd}) {
    if (fd >= 0) ::close(fd);
  }
  i.listen_fd = i.epoll_fd = i.wake_fd = -1;
}

int HttpFront::port() const { return impl_->port; }
const HttpFrontCounters& HttpFront::counters() const { return impl_->counters; }

}  // namespace navchat::rpc
