#include "simulator/json_util.h"

#include <fstream>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/match.h"
#include "nlohmann/json.hpp"

namespace navchat::sim::json {
namespace {

std::string TypeName(simdjson::dom::element_type t) {
  switch (t) {
    case simdjson::dom::element_type::ARRAY: return "an array";
    case simdjson::dom::element_type::OBJECT: return "an object";
    case simdjson::dom::element_type::INT64:
    case simdjson::dom::element_type::UINT64:
    case simdjson::dom::element_type::DOUBLE: return "a number";
    case simdjson::dom::element_type::STRING: return "a string";
    case simdjson::dom::element_type::BOOL: return "a boolean";
    case simdjson::dom::element_type::NULL_VALUE: return "null";
  }
  return "an unknown type";
}

absl::Status TypeError(simdjson::dom::element e, absl::string_view where, absl::string_view expected) {
  return absl::InvalidArgumentError(absl::StrCat(where, ": expected ", expected, ", got ", TypeName(e.type())));
}

}  // namespace

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open file"));
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) return absl::DataLossError(absl::StrCat(path, ": read error"));
  return std::move(buffer).str();
}

absl::StatusOr<simdjson::dom::element> Parse(simdjson::dom::parser& parser, absl::string_view text,
                                             absl::string_view source) {
  simdjson::dom::element doc;
  auto error = parser.parse(text.data(), text.size(), /*realloc_if_needed=*/true).get(doc);
  if (!error) return doc;
  // simdjson reports no position: ask nlohmann for a line and column.
  std::string detail = simdjson::error_message(error);
  try {
    (void)nlohmann::json::parse(text.begin(), text.end());
  } catch (const nlohmann::json::exception& e) {  // parse_error, and out_of_range for a number like 1e999
    detail = e.what();
    const absl::string_view head = "[json.exception.parse_error.101] ";
    if (absl::StartsWith(detail, head)) detail = detail.substr(head.size());
  }
  return absl::InvalidArgumentError(absl::StrCat(source, ": invalid JSON: ", detail));
}

absl::StatusOr<simdjson::dom::element> Field(simdjson::dom::object obj, absl::string_view key,
                                             absl::string_view where) {
  simdjson::dom::element e;
  if (obj.at_key(Std(key)).get(e)) return absl::InvalidArgumentError(absl::StrCat(where, ".", key, ": missing"));
  return e;
}

absl::StatusOr<absl::string_view> String(simdjson::dom::element e, absl::string_view where) {
  std::string_view s;
  if (e.get_string().get(s)) return TypeError(e, where, "a string");
  return Absl(s);
}

absl::StatusOr<double> Number(simdjson::dom::element e, absl::string_view where) {
  double d;
  if (e.get_double().get(d)) return TypeError(e, where, "a number");
  return d;
}

absl::StatusOr<int64_t> Integer(simdjson::dom::element e, absl::string_view where) {
  int64_t i;
  if (e.get_int64().get(i)) return TypeError(e, where, "an integer");
  return i;
}

absl::StatusOr<bool> Bool(simdjson::dom::element e, absl::string_view where) {
  bool b;
  if (e.get_bool().get(b)) return TypeError(e, where, "a boolean");
  return b;
}

absl::StatusOr<simdjson::dom::array> Array(simdjson::dom::element e, absl::string_view where) {
  simdjson::dom::array a;
  if (e.get_array().get(a)) return TypeError(e, where, "an array");
  return a;
}

absl::StatusOr<simdjson::dom::object> Object(simdjson::dom::element e, absl::string_view where) {
  simdjson::dom::object o;
  if (e.get_object().get(o)) return TypeError(e, where, "an object");
  return o;
}

}  // namespace navchat::sim::json
