// The HTTP front: its parsers on hand-made heads and bodies, and a front on loopback driven through raw
// sockets the way an attacker would (chunked floods, slow bodies, wrong Hosts, handlers that throw).
#include "rpc/http_front.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
// Last: <resolv.h>, which httplib includes, defines _res, a name Eigen uses.
#include <httplib.h>

namespace navchat::rpc {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::StartsWith;

TEST(HttpParsersTest, HeadsAreParsedAndMalformedOnesRefusedWithTheirStatus) {
  HttpHead head;
  HttpRefusal refusal;
  ASSERT_TRUE(ParseHttpHead("POST /api/act?seat=x HTTP/1.1\r\nHost: localhost:8080\r\nContent-Length:  12 ", &head,
                            &refusal).ok());
  EXPECT_EQ(head.method, "POST");
  EXPECT_EQ(head.target, "/api/act?seat=x");
  ASSERT_NE(head.Find("content-length"), nullptr);
  EXPECT_EQ(*head.Find("content-length"), "12");
  EXPECT_EQ(*head.Find("host"), "localhost:8080");

  struct Case {
    const char* head;
    int status;
    const char* says;
  } cases[] = {
      {"GET / HTTP/1.1", 400, "Host"},
      {"GET / HTTP/2.0\r\nHost: a", 505, "version"},
      {"GET  / HTTP/1.1\r\nHost: a", 400, "request line"},
      {"GET /\x01 HTTP/1.1\r\nHost: a", 400, "target"},
      {"GET / HTTP/1.1\r\nHost: a\r\n folded", 400, "folding"},
      {"GET / HTTP/1.1\r\nHost a", 400, "NAME: VALUE"},
      {"GET / HTTP/1.1\r\nHost: a\x7f", 400, "control"},
      {"GET / HTTP/1.1\r\nHost: a\r\nHost: b", 400, "Host: given twice"},
  };
  for (const Case& c : cases) {
    EXPECT_FALSE(ParseHttpHead(c.head, &head, &refusal).ok()) << c.head;
    EXPECT_EQ(refusal.status, c.status) << c.head;
    EXPECT_THAT(refusal.message, HasSubstr(c.says)) << c.head;
  }
}

TEST(HttpParsersTest, FramingIsOneOfLengthOrChunkedAndBoundedBeforeTheBodyIsRead) {
  auto framing = [](const std::string& head_text, HttpFraming* f, HttpRefusal* r) {
    HttpHead head;
    EXPECT_TRUE(ParseHttpHead(head_text, &head, r).ok()) << head_text;
    return HttpFramingOf(head, 16384, f, r);
  };
  HttpFraming f;
  HttpRefusal r;
  ASSERT_TRUE(framing("POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 16384", &f, &r).ok());
  EXPECT_EQ(f.content_length, 16384u);
  ASSERT_TRUE(framing("POST / HTTP/1.1\r\nHost: a\r\nTransfer-Encoding: Chunked\r\nExpect: 100-continue", &f, &r).ok());
  EXPECT_TRUE(f.chunked && f.expect_continue);
  ASSERT_TRUE(framing("GET / HTTP/1.1\r\nHost: a", &f, &r).ok());
  EXPECT_EQ(f.content_length, 0u);

  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 16385", &f, &r).ok());
  EXPECT_EQ(r.status, 413);
  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 99999999999999999999999", &f, &r).ok());
  EXPECT_EQ(r.status, 400);
  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a\r\nContent-Length: -1", &f, &r).ok());
  EXPECT_EQ(r.status, 400);
  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 1\r\nContent-Length: 2", &f, &r).ok());
  EXPECT_EQ(r.status, 400);
  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 1\r\nTransfer-Encoding: chunked", &f, &r).ok());
  EXPECT_EQ(r.status, 400);
  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a\r\nTransfer-Encoding: gzip, chunked", &f, &r).ok());
  EXPECT_EQ(r.status, 501);
  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a", &f, &r).ok());
  EXPECT_EQ(r.status, 411);
  EXPECT_FALSE(framing("POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 1\r\nExpect: 200-ok", &f, &r).ok());
  EXPECT_EQ(r.status, 417);
}

TEST(HttpParsersTest, ChunkedBodiesDecodeAndStopAtTheBoundAsSoonAsASizeSaysSo) {
  std::string body;
  size_t used = 0;
  const std::string raw = "5;ext=1\r\nhello\r\n6\r\n world\r\n0\r\nX-Trailer: 1\r\n\r\nNEXT";
  ASSERT_EQ(DecodeChunked(raw, 100, &body, &used), ChunkedResult::kDone);
  EXPECT_EQ(body, "hello world");
  EXPECT_EQ(raw.substr(used), "NEXT");
  for (size_t cut = 0; cut + 4 < raw.size() - 4; ++cut) {
    EXPECT_EQ(DecodeChunked(raw.substr(0, cut), 100, &body, &used), ChunkedResult::kMore) << cut;
  }
  EXPECT_EQ(DecodeChunked("ffffffff\r\n", 16384, &body, &used), ChunkedResult::kTooLarge);
  EXPECT_EQ(DecodeChunked("8\r\n12345678\r\n8\r\n", 10, &body, &used), ChunkedResult::kTooLarge);
  EXPECT_EQ(DecodeChunked("zz\r\n", 100, &body, &used), ChunkedResult::kBad);
  EXPECT_EQ(DecodeChunked("2\r\nabc\r\n", 100, &body, &used), ChunkedResult::kBad);
  EXPECT_EQ(DecodeChunked("11111111111111111\r\n", 100, &body, &used), ChunkedResult::kBad);
  EXPECT_EQ(DecodeChunked(std::string(100, '1'), 100, &body, &used), ChunkedResult::kBad);

  // Resumed byte by byte on one state, it decodes the same body (and never re-reads a whole chunk).
  ChunkedState state;
  ChunkedResult r = ChunkedResult::kMore;
  size_t fed = 0;
  while (r == ChunkedResult::kMore && fed < raw.size()) r = DecodeChunked(raw.substr(0, ++fed), 100, &state);
  ASSERT_EQ(r, ChunkedResult::kDone);
  EXPECT_EQ(state.body, "hello world");
  EXPECT_EQ(raw.substr(state.pos), "NEXT");
}

TEST(HttpParsersTest, HostsAreMatchedByNameWithoutPort) {
  const std::vector<std::string> loopback = LoopbackHosts();
  for (const char* ok : {"localhost", "localhost:8080", "127.0.0.1:1", "[::1]:80", "[::1]", "LOCALHOST.", "localhost.:9"}) {
    EXPECT_TRUE(HostAllowed(ok, loopback)) << ok;
  }
  for (const char* bad : {"", "evil.example", "evil.example:8080", "localhost.evil.example", "127.0.0.2", "::1",
                          "[::1]x", "[::1", "127.0.0.1:8080:1"}) {
    EXPECT_FALSE(HostAllowed(bad, loopback)) << bad;
  }
  EXPECT_TRUE(HostAllowed("study.lab.example:443", {"study.lab.example"}));
}

// ---- A front on loopback ----

int Connect(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(port);
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return -1;
  }
  timeval tv{10, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  return fd;
}

bool SendAll(int fd, const std::string& bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::send(fd, bytes.data() + done, bytes.size() - done, MSG_NOSIGNAL);
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

std::string ReadAll(int fd) {
  std::string out;
  char buf[4096];
  for (;;) {
    const ssize_t n = ::recv(fd, buf, sizeof(buf), 0);
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  return out;
}

std::string Exchange(int port, const std::string& request) {
  const int fd = Connect(port);
  if (fd < 0) return "";
  SendAll(fd, request);
  std::string out = ReadAll(fd);
  ::close(fd);
  return out;
}

class HttpFrontTest : public ::testing::Test {
 protected:
  void SetUp() override {
    HttpFrontOptions o;
    o.name = "test";
    o.request_deadline = absl::Seconds(2);
    o.workers = 2;
    o.max_connections = 64;
    o.allowed_hosts = LoopbackHosts();
    front_ = std::make_unique<HttpFront>(o);
    front_->routes().Get("/hi", [](const httplib::Request&, httplib::Response& res) { res.set_content("hi", "text/plain"); });
    front_->routes().Post("/echo", [](const httplib::Request& req, httplib::Response& res) {
      res.set_content(absl::StrCat(req.body.size(), ":", req.body), "text/plain");
    });
    front_->routes().Get("/throw", [](const httplib::Request&, httplib::Response&) {
      throw std::runtime_error("secret detail");
    });
    ASSERT_TRUE(front_->Start().ok());
  }
  std::unique_ptr<HttpFront> front_;
};

TEST_F(HttpFrontTest, RoutesWholeRequestsWithTheSecurityHeaders) {
  const std::string r = Exchange(front_->port(), "GET /hi HTTP/1.1\r\nHost: localhost\r\n\r\n");
  EXPECT_THAT(r, StartsWith("HTTP/1.1 200"));
  EXPECT_THAT(r, HasSubstr("X-Frame-Options: DENY"));
  EXPECT_THAT(r, HasSubstr("Referrer-Policy: no-referrer"));
  EXPECT_THAT(r, HasSubstr("\r\n\r\nhi"));
  const std::string chunked = Exchange(front_->port(),
      "POST /echo HTTP/1.1\r\nHost: localhost\r\nTransfer-Encoding: chunked\r\n\r\n3\r\nabc\r\n2\r\nde\r\n0\r\n\r\n");
  EXPECT_THAT(chunked, HasSubstr("\r\n\r\n5:abcde"));
  const std::string sized = Exchange(front_->port(), "POST /echo HTTP/1.1\r\nHost: 127.0.0.1:1\r\nContent-Length: 3\r\n\r\nxyz");
  EXPECT_THAT(sized, HasSubstr("\r\n\r\n3:xyz"));
}

TEST_F(HttpFrontTest, AChunkedFloodIsRefusedOnceItPassesTheBoundNotReadWhole) {
  const int fd = Connect(front_->port());
  ASSERT_GE(fd, 0);
  ASSERT_TRUE(SendAll(fd, "POST /echo HTTP/1.1\r\nHost: localhost\r\nTransfer-Encoding: chunked\r\n\r\n"));
  const std::string chunk = absl::StrCat("1000\r\n", std::string(4096, 'x'), "\r\n");
  size_t sent = 0;
  // The server answers 413 after 16 KiB; sending the remaining 64 MiB must fail (the connection closes).
  bool refused = false;
  for (int i = 0; i < 16384 && !refused; ++i) {
    if (!SendAll(fd, chunk)) refused = true;
    sent += chunk.size();
  }
  const std::string r = ReadAll(fd);
  ::close(fd);
  EXPECT_THAT(r, StartsWith("HTTP/1.1 413"));
  EXPECT_THAT(r, HasSubstr("chunked"));
  EXPECT_TRUE(refused) << "sent " << sent << " bytes and the server kept reading";
  EXPECT_EQ(front_->counters().too_large.load(), 1u);
}

TEST_F(HttpFrontTest, SlowClientsHoldNoWorkerAndAreCutAtTheDeadline) {
  const int idle = Connect(front_->port());  // sends nothing, like a browser's preconnected socket
  std::vector<int> slow;
  for (int i = 0; i < 40; ++i) {  // 20 times the workers
    const int fd = Connect(front_->port());
    ASSERT_GE(fd, 0);
    SendAll(fd, "POST /echo HTTP/1.1\r\nHost: localhost\r\nContent-Length: 1000\r\n\r\nab");
    slow.push_back(fd);
  }
  // Answered while every slow connection is still waiting for its deadline (2 s): none has an answer yet.
  EXPECT_THAT(Exchange(front_->port(), "GET /hi HTTP/1.1\r\nHost: localhost\r\n\r\n"), StartsWith("HTTP/1.1 200"));
  for (int fd : slow) {
    char c;
    EXPECT_EQ(::recv(fd, &c, 1, MSG_DONTWAIT), -1) << "a slow connection was answered before the whole request";
  }
  for (int fd : slow) {
    EXPECT_THAT(ReadAll(fd), StartsWith("HTTP/1.1 408"));
    ::close(fd);
  }
  EXPECT_EQ(front_->counters().timed_out.load(), 40u);
  EXPECT_EQ(ReadAll(idle), "") << "an idle connection is closed without an answer";
  ::close(idle);
}

TEST_F(HttpFrontTest, WrongHostsHandlerExceptionsAndBadFramingGetClearAnswersWithoutInternals) {
  const std::string host = Exchange(front_->port(), "GET /hi HTTP/1.1\r\nHost: attacker.example\r\n\r\n");
  EXPECT_THAT(host, StartsWith("HTTP/1.1 421"));
  EXPECT_THAT(host, HasSubstr("attacker.example"));
  // A Host that is not UTF-8, quoted in the refusal, once ended the process (the JSON writer threw).
  EXPECT_THAT(Exchange(front_->port(), "GET /hi HTTP/1.1\r\nHost: \xff\xfe\r\n\r\n"), StartsWith("HTTP/1.1 421"));
  const std::string thrown = Exchange(front_->port(), "GET /throw HTTP/1.1\r\nHost: localhost\r\n\r\n");
  EXPECT_THAT(thrown, StartsWith("HTTP/1.1 500"));
  EXPECT_THAT(thrown, Not(HasSubstr("secret detail")));
  EXPECT_THAT(thrown, Not(HasSubstr("EXCEPTION_WHAT")));
  EXPECT_THAT(Exchange(front_->port(), "POST /echo HTTP/1.1\r\nHost: localhost\r\n\r\n"), StartsWith("HTTP/1.1 411"));
  EXPECT_THAT(Exchange(front_->port(), absl::StrCat("GET /hi HTTP/1.1\r\nHost: localhost\r\nX: ", std::string(20000, 'a'))),
              StartsWith("HTTP/1.1 431"));
  EXPECT_THAT(Exchange(front_->port(), "POST /echo HTTP/1.1\r\nHost: localhost\r\nContent-Length: 20000\r\n\r\n"),
              StartsWith("HTTP/1.1 413"));
  // And it still serves.
  EXPECT_THAT(Exchange(front_->port(), "GET /hi HTTP/1.1\r\nHost: localhost\r\n\r\n"), StartsWith("HTTP/1.1 200"));
}

TEST_F(HttpFrontTest, ConnectionsBeyondTheCapAreAnsweredBusyAtOnce) {
  std::vector<int> held;
  for (int i = 0; i < 64; ++i) held.push_back(Connect(front_->port()));
  absl::SleepFor(absl::Milliseconds(200));  // accepted by the front
  EXPECT_THAT(Exchange(front_->port(), "GET /hi HTTP/1.1\r\nHost: localhost\r\n\r\n"), StartsWith("HTTP/1.1 503"));
  for (int fd : held) ::close(fd);
  absl::SleepFor(absl::Milliseconds(300));
  EXPECT_THAT(Exchange(front_->port(), "GET /hi HTTP/1.1\r\nHost: localhost\r\n\r\n"), StartsWith("HTTP/1.1 200"));
}

}  // namespace
}  // namespace navchat::rpc
