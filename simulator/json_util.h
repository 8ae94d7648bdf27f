// Small helpers over simdjson's DOM that turn type errors into messages naming file and element.
#ifndef NAVCHAT_SIMULATOR_JSON_UTIL_H_
#define NAVCHAT_SIMULATOR_JSON_UTIL_H_

#include <string>
#include <string_view>

#include "absl/strings/string_view.h"

#include "absl/status/statusor.h"
#include "simdjson.h"

namespace navchat::sim::json {

// simdjson speaks std::string_view; Debian's Abseil has its own absl::string_view.
inline std::string_view Std(absl::string_view s) { return {s.data(), s.size()}; }
inline absl::string_view Absl(std::string_view s) { return {s.data(), s.size()}; }

// Reads a whole file; NotFound naming the path when it cannot be opened.
absl::StatusOr<std::string> ReadFile(const std::string& path);

// Parses `text` into `parser`'s document. InvalidArgument "<source>: invalid JSON at line L, column C:
// ..." on malformed input (the location comes from a second, diagnostic parse).
absl::StatusOr<simdjson::dom::element> Parse(simdjson::dom::parser& parser, absl::string_view text,
                                             absl::string_view source);

// Typed field access; errors read "<where>.<key>: missing" / "<where>.<key>: expected a string".
absl::StatusOr<simdjson::dom::element> Field(simdjson::dom::object obj, absl::string_view key, absl::string_view where);
absl::StatusOr<absl::string_view> String(simdjson::dom::element e, absl::string_view where);
absl::StatusOr<double> Number(simdjson::dom::element e, absl::string_view where);
absl::StatusOr<int64_t> Integer(simdjson::dom::element e, absl::string_view where);
absl::StatusOr<bool> Bool(simdjson::dom::element e, absl::string_view where);
absl::StatusOr<simdjson::dom::array> Array(simdjson::dom::element e, absl::string_view where);
absl::StatusOr<simdjson::dom::object> Object(simdjson::dom::element e, absl::string_view where);

}  // namespace navchat::sim::json

#endif  // NAVCHAT_SIMULATOR_JSON_UTIL_H_
