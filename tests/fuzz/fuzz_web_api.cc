// libFuzzer: the web page's request bodies and a person's text (clients/player_input.h). Properties: a
// body is an answer or a named error, never an exception; a cleaned utterance is valid UTF-8 within the
// bound, with no control or bidi-override character left.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "clients/player_input.h"
#include "nlohmann/json.hpp"

namespace {

void CheckClean(const std::string& s) {
  if (s.empty() || s.size() > static_cast<size_t>(navchat::clients::human::kMaxUtteranceBytes)) std::abort();
  for (size_t i = 0; i < s.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c < 0x20 || c == 0x7f) std::abort();
    if (c == 0xE2 && i + 2 < s.size() && static_cast<unsigned char>(s[i + 1]) == 0x80 &&
        static_cast<unsigned char>(s[i + 2]) >= 0xAA && static_cast<unsigned char>(s[i + 2]) <= 0xAE) {
      std::abort();  // U+202A..U+202E
    }
  }
  (void)nlohmann::json::parse(nlohmann::json(s).dump());  // valid UTF-8, or dump() throws: a crash here
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  namespace h = navchat::clients::human;
  if (absl::StatusOr<std::string> clean = h::CleanUtterance(text); clean.ok()) CheckClean(*clean);
  for (const char* kind : {"question", "move"}) {
    absl::StatusOr<std::string> reply = h::ParseActBody(text, kind, 7, 3);
    if (reply.ok()) {
      const nlohmann::json j = nlohmann::json::parse(*reply);
      if (j.contains("text")) CheckClean(j["text"].get<std::string>());
      if (j.contains("move") && (j["move"].get<int64_t>() < 1 || j["move"].get<int64_t>() > 3)) std::abort();
    } else if (reply.status().message().empty()) {
      std::abort();
    }
  }
  (void)h::ParseCreateGameBody(text);
  return 0;
}
