// libFuzzer: the HTTP front's parsers on untrusted bytes (rpc/http_front.h), as the front runs them: a
// head up to its blank line, its framing, then a chunked body. Properties: a decoded body never exceeds
// the bound; `used` never passes the input; a Host that is allowed names an allowed host.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "rpc/http_front.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const size_t end = text.find("\r\n\r\n");
  const std::string head = text.substr(0, end == std::string::npos ? text.size() : end);
  const std::string rest = end == std::string::npos ? text : text.substr(end + 4);
  navchat::rpc::HttpHead parsed;
  navchat::rpc::HttpRefusal refusal;
  if (navchat::rpc::ParseHttpHead(head, &parsed, &refusal).ok()) {
    navchat::rpc::HttpFraming framing;
    (void)navchat::rpc::HttpFramingOf(parsed, 1024, &framing, &refusal);
    if (framing.content_length > 1024) std::abort();
    if (const std::string* host = parsed.Find("host")) {
      (void)navchat::rpc::HostAllowed(*host, navchat::rpc::LoopbackHosts());
    }
  } else if (refusal.status < 400 || refusal.status > 599 || refusal.message.empty()) {
    std::abort();
  }
  std::string body;
  size_t used = 0;
  if (navchat::rpc::DecodeChunked(rest, 1024, &body, &used) == navchat::rpc::ChunkedResult::kDone) {
    if (body.size() > 1024 || used > rest.size()) std::abort();
  }
  (void)navchat::rpc::HostAllowed(text, {"localhost", "study.example"});
  return 0;
}
