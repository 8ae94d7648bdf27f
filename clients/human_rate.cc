#include "clients/human_rate.h"

#include <fcntl.h>
#include <pthread.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <memory>
#include <random>
#include <set>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "clients/launcher.h"
#include "google/protobuf/util/json_util.h"
#include "navchat/v1/agents.pb.h"
#include "nlohmann/json.hpp"
#include "openssl/crypto.h"
#include "openssl/sha.h"
#include "rpc/http_front.h"
// Last: <resolv.h>, which httplib includes, defines _res.
#include <httplib.h>

namespace navchat::clients {
namespace rate {

extern const char kRatePageHtml[];
extern const char kRatePageJs[];
extern const char kRatePageCss[];

namespace {

using json = nlohmann::json;

constexpr size_t kMaxLineBytes = 4u << 20;          // one games.jsonl line
constexpr uint64_t kMaxGamesFileBytes = 1ull << 30;  // one games.jsonl
constexpr uint64_t kMaxJsonFileBytes = 256ull << 20; // a references file, study.json, judgements.jsonl
constexpr int kMaxRaters = 1000;
constexpr int kMaxItems = 100000;

std::string Dump(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

// Valid UTF-8 (bad bytes as U+FFFD), control characters dropped, whitespace runs as one space, trimmed,
// cut to kMaxTurnBytes on a character boundary.
std::string CleanText(const std::string& in, bool lowercase) {
  std::string out;
  bool space = false;
  auto put = [&](absl::string_view s) {
    if (space && !out.empty()) out.push_back(' ');
    space = false;
    out.append(s.data(), s.size());
  };
  for (size_t i = 0; i < in.size();) {
    const unsigned char c = static_cast<unsigned char>(in[i]);
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r') {
      space = true;
      ++i;
      continue;
    }
    if (c < 0x20 || c == 0x7f) {
      ++i;
      continue;
    }
    if (c < 0x80) {
      const char ch = lowercase ? absl::ascii_tolower(c) : static_cast<char>(c);
      put(absl::string_view(&ch, 1));
      ++i;
      continue;
    }
    int len = c >= 0xf0 && c <= 0xf4 ? 4 : c >= 0xe0 ? 3 : c >= 0xc2 && c < 0xe0 ? 2 : 0;
    bool ok = len > 0 && i + len <= in.size();
    for (int k = 1; ok && k < len; ++k) ok = (static_cast<unsigned char>(in[i + k]) & 0xc0) == 0x80;
    if (ok && len == 3) {  // no overlong forms, no surrogates
      const unsigned char d = static_cast<unsigned char>(in[i + 1]);
      ok = !(c == 0xe0 && d < 0xa0) && !(c == 0xed && d >= 0xa0);
    }
    if (ok && len == 4) {
      const unsigned char d = static_cast<unsigned char>(in[i + 1]);
      ok = !(c == 0xf0 && d < 0x90) && !(c == 0xf4 && d >= 0x90);
    }
    if (ok && len == 2 && c == 0xc2 && static_cast<unsigned char>(in[i + 1]) < 0xa0) {
      i += 2;  // C1 controls
      continue;
    }
    if (ok) {
      put(absl::string_view(in.data() + i, len));
      i += len;
    } else {
      put("\xef\xbf\xbd");
      ++i;
    }
  }
  if (out.size() > kMaxTurnBytes) {
    size_t cut = kMaxTurnBytes - 3;
    while (cut > 0 && (static_cast<unsigned char>(out[cut]) & 0xc0) == 0x80) --cut;
    out.resize(cut);
    out += "\xe2\x80\xa6";  // …
  }
  return out;
}

void AddTurn(std::vector<Turn>& turns, bool navigator, const std::string& text, bool& cut) {
  if (text.empty()) return;
  if (turns.size() >= kMaxTurns) {
    cut = true;
    return;
  }
  turns.push_back({navigator, text});
}

std::string Sha256Hex(absl::string_view data) {
  unsigned char d[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(data.data()), data.size(), d);
  std::string out;
  for (unsigned char c : d) absl::StrAppendFormat(&out, "%02x", c);
  return out;
}

std::string Digest(const std::string& token) {
  unsigned char d[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(token.data()), token.size(), d);
  return std::string(reinterpret_cast<const char*>(d), sizeof(d));
}

// A whole file, at most `max` bytes: NotFound when it cannot be read, ResourceExhausted past `max`.
absl::StatusOr<std::string> ReadBounded(const std::string& path, uint64_t max, const char* what) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return absl::NotFoundError(absl::StrCat(what, " ", path, ": cannot read (", std::strerror(errno), ")"));
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    return absl::InvalidArgumentError(absl::StrCat(what, " ", path, ": not a regular file"));
  }
  if (static_cast<uint64_t>(st.st_size) > max) {
    ::close(fd);
    return absl::ResourceExhaustedError(
        absl::StrCat(what, " ", path, ": ", st.st_size, " bytes, more than the ", max, " this reads"));
  }
  std::string out;
  out.resize(static_cast<size_t>(st.st_size));
  size_t got = 0;
  while (got < out.size()) {
    const ssize_t n = ::read(fd, out.data() + got, out.size() - got);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    got += static_cast<size_t>(n);
  }
  ::close(fd);
  out.resize(got);
  return out;
}

// Writes `path` whole or not at all (a temporary file, fsync, rename, fsync of the folder), mode `mode`.
absl::Status WriteWhole(const std::string& path, const std::string& text, mode_t mode) {
  const std::string tmp = absl::StrCat(path, ".tmp.", ::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, mode);
  if (fd < 0) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot write (", std::strerror(errno), ")"));
  ::fchmod(fd, mode);
  size_t put = 0;
  while (put < text.size()) {
    const ssize_t n = ::write(fd, text.data() + put, text.size() - put);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    put += static_cast<size_t>(n);
  }
  const bool synced = ::fsync(fd) == 0;
  ::close(fd);
  if (put != text.size() || !synced || ::rename(tmp.c_str(), path.c_str()) != 0) {
    ::unlink(tmp.c_str());
    return absl::DataLossError(absl::StrCat(path, ": write failed (", std::strerror(errno), ")"));
  }
  const size_t slash = path.rfind('/');
  const std::string dir = slash == std::string::npos ? "." : path.substr(0, slash == 0 ? 1 : slash);
  if (const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return absl::OkStatus();
}

std::string HistoryName(const std::string& h) {
  if (h == "HISTORY_ALL") return "all";
  if (h == "HISTORY_LAST_QA") return "last-qa";
  if (h == "HISTORY_TARGET") return "target";
  return h;
}

json TurnsJson(const std::vector<Turn>& turns) {
  json out = json::array();
  for (const Turn& t : turns) out.push_back({{"speaker", t.navigator ? "navigator" : "guide"}, {"text", t.text}});
  return out;
}

absl::StatusOr<std::vector<Turn>> TurnsFromJson(const json& j, const std::string& where) {
  if (!j.is_array()) return absl::InvalidArgumentError(absl::StrCat(where, ": not a list of turns"));
  std::vector<Turn> out;
  for (const json& t : j) {
    if (!t.is_object() || !t.contains("speaker") || !t["speaker"].is_string() || !t.contains("text") ||
        !t["text"].is_string()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": a turn is not {speaker, text}"));
    }
    out.push_back({t["speaker"] == "navigator", t["text"].get<std::string>()});
  }
  return out;
}

int ParseSource(const json& j) {
  if (!j.is_string()) return -2;
  const std::string s = j.get<std::string>();
  if (s == "A") return kA;
  if (s == "B") return kB;
  if (s == "human") return kHuman;
  if (s == "equal") return -1;
  return -2;
}

uint64_t Mix(uint64_t x) {  // splitmix64
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

template <typename T>
void Shuffle(std::vector<T>& v, std::mt19937_64& rng) {
  for (size_t i = v.size(); i > 1; --i) {
    std::uniform_int_distribution<size_t> pick(0, i - 1);
    std::swap(v[i - 1], v[pick(rng)]);
  }
}

// The deck: every item once, in an order drawn from the seed; rater r deals from position r * per_rater.
std::vector<int> Deck(const Study& s) {
  std::vector<int> deck(s.items.size());
  for (size_t i = 0; i < deck.size(); ++i) deck[i] = static_cast<int>(i);
  std::mt19937_64 rng(Mix(s.options.seed));
  Shuffle(deck, rng);
  return deck;
}

Rater Deal(const Study& s, const std::vector<int>& deck, int r) {
  Rater out;
  out.seat = absl::StrCat("r", r + 1);
  out.token = RandomToken();
  const size_t m = deck.size(), k = static_cast<size_t>(s.per_rater);
  for (size_t j = 0; j < k; ++j) out.items.push_back(deck[(static_cast<size_t>(r) * k + j) % m]);
  std::mt19937_64 rng(Mix(s.options.seed ^ Mix(static_cast<uint64_t>(r) + 1)));
  Shuffle(out.items, rng);
  std::bernoulli_distribution coin(0.5);
  for (size_t j = 0; j < k; ++j) out.swapped.push_back(coin(rng));
  return out;
}

}  // namespace

const char* SourceLabel(int source) {
  switch (source) {
    case kA: return "A";
    case kB: return "B";
    case kHuman: return "human";
    default: return "equal";
  }
}

// ---- Inputs ----

absl::StatusOr<std::map<std::string, EpisodeDialogue>> LoadGames(const std::string& path, const std::string& history,
                                                                 LoadStats* stats) {
  LoadStats local;
  LoadStats& st = stats ? *stats : local;
  absl::StatusOr<std::string> text = ReadBounded(path, kMaxGamesFileBytes, "--games");
  if (!text.ok()) return text.status();
  // Per condition: episode -> dialogue.
  std::map<std::string, std::map<std::string, EpisodeDialogue>> by_history;
  std::map<std::string, int> first_line_of;  // "history\nepisode" -> line
  size_t pos = 0;
  int n = 0;
  while (pos < text->size()) {
    size_t end = text->find('\n', pos);
    if (end == std::string::npos) end = text->size();
    const absl::string_view line(text->data() + pos, end - pos);
    pos = end + 1;
    ++n;
    const std::string where = absl::StrCat(path, ":", n);
    if (line.size() > kMaxLineBytes) {
      return absl::ResourceExhaustedError(absl::StrCat(where, ": a line of ", line.size(), " bytes, more than ", kMaxLineBytes));
    }
    if (absl::StripAsciiWhitespace(line).empty()) continue;
    ++st.lines;
    json j = json::parse(line.begin(), line.end(), nullptr, false);
    if (!j.is_object()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": not a JSON object (a navchat games.jsonl line: "
                                                     "{\"history\", \"episode_id\", \"ok\", \"record\"})"));
    }
    if (!j.contains("ok") || !j["ok"].is_boolean()) return absl::InvalidArgumentError(absl::StrCat(where, ": ok: missing or not true/false"));
    if (!j.contains("episode_id") || !j["episode_id"].is_string()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": episode_id: missing or not a string"));
    }
    if (!j.contains("history") || !j["history"].is_string()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": history: missing or not a string"));
    }
    const std::string episode = j["episode_id"].get<std::string>();
    const std::string h = HistoryName(j["history"].get<std::string>());
    if (!j["ok"].get<bool>()) {
      ++st.failed;
      continue;
    }
    if (!j.contains("record") || !j["record"].is_object()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": record: missing or not an object (an ok line has one)"));
    }
    v1::GameRecord r;
    if (const auto ps = google::protobuf::util::JsonStringToMessage(j["record"].dump(), &r); !ps.ok()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": record: not a GameRecord (", std::string(ps.message()), ")"));
    }
    if (r.episode_id() != episode) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": record.episode_id '", r.episode_id(), "' is not the line's episode_id '", episode, "'"));
    }
    const std::string key = absl::StrCat(h, "\n", episode);
    if (auto it = first_line_of.find(key); it != first_line_of.end()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": episode '", episode, "' (history ", h,
                                                     ") again: first at line ", it->second));
    }
    first_line_of[key] = n;
    EpisodeDialogue d{episode, r.scan(), r.target(), {}, n, false};
    for (const v1::Exchange& e : r.exchanges()) {
      AddTurn(d.turns, true, CleanText(e.question(), false), d.cut);
      AddTurn(d.turns, false, CleanText(e.answer(), false), d.cut);
    }
    by_history[h][episode] = std::move(d);
  }
  std::string chosen = history;
  if (chosen.empty()) {
    if (by_history.size() > 1) {
      std::string names;
      for (const auto& [h, _] : by_history) absl::StrAppend(&names, names.empty() ? "" : ", ", h);
      return absl::InvalidArgumentError(
          absl::StrCat("--games ", path, ": games of several history conditions (", names, "): choose one with --history"));
    }
    if (by_history.empty()) return std::map<std::string, EpisodeDialogue>{};
    chosen = by_history.begin()->first;
  }
  for (const auto& [h, eps] : by_history) {
    if (h != chosen) st.other_history += static_cast<int>(eps.size());
  }
  std::map<std::string, EpisodeDialogue> out = std::move(by_history[chosen]);
  for (const auto& [id, d] : out) {
    st.empty += d.turns.empty() ? 1 : 0;
    st.cut += d.cut ? 1 : 0;
  }
  return out;
}

absl::StatusOr<std::map<std::string, EpisodeDialogue>> LoadReferences(const std::string& path, LoadStats* stats) {
  LoadStats local;
  LoadStats& st = stats ? *stats : local;
  absl::StatusOr<std::string> text = ReadBounded(path, kMaxJsonFileBytes, "--references");
  if (!text.ok()) return text.status();
  json j = json::parse(*text, nullptr, false);
  if (!j.is_array()) return absl::InvalidArgumentError(absl::StrCat("--references ", path, ": not a JSON list of CVDN or NDH games"));
  struct Raw {
    std::string id, scan, target;
    int game = -1;
    bool ndh = false;
    std::vector<std::pair<bool, std::string>> dialog;
  };
  std::vector<Raw> raws;
  for (size_t i = 0; i < j.size(); ++i) {
    const json& e = j[i];
    const std::string where = absl::StrCat("--references ", path, ": element ", i);
    if (!e.is_object()) return absl::InvalidArgumentError(absl::StrCat(where, ": not an object"));
    Raw r;
    r.ndh = e.contains("inst_idx");
    const char* id_field = r.ndh ? "inst_idx" : "idx";
    if (!e.contains(id_field) || !(e[id_field].is_number_integer() || e[id_field].is_string())) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": neither inst_idx (NDH) nor idx (CVDN) is an integer"));
    }
    r.id = e[id_field].is_string() ? e[id_field].get<std::string>() : std::to_string(e[id_field].get<int64_t>());
    if (!e.contains("scan") || !e["scan"].is_string()) return absl::InvalidArgumentError(absl::StrCat(where, ": scan: missing or not a string"));
    if (!e.contains("target") || !e["target"].is_string()) return absl::InvalidArgumentError(absl::StrCat(where, ": target: missing or not a string"));
    r.scan = e["scan"].get<std::string>();
    r.target = e["target"].get<std::string>();
    if (!e.contains("dialog_history") || !e["dialog_history"].is_array()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": dialog_history: missing or not a list"));
    }
    for (size_t t = 0; t < e["dialog_history"].size(); ++t) {
      const json& turn = e["dialog_history"][t];
      if (!turn.is_object() || !turn.contains("role") || !turn["role"].is_string() || !turn.contains("message") ||
          !turn["message"].is_string()) {
        return absl::InvalidArgumentError(absl::StrCat(where, ": dialog_history[", t, "]: not {role, message}"));
      }
      const std::string role = turn["role"].get<std::string>();
      if (role != "navigator" && role != "oracle") {
        return absl::InvalidArgumentError(absl::StrCat(where, ": dialog_history[", t, "].role '", role, "': navigator or oracle"));
      }
      r.dialog.emplace_back(role == "navigator", turn["message"].get<std::string>());
    }
    if (r.ndh) {
      if (!e.contains("game_idx") || !e["game_idx"].is_number_integer()) {
        return absl::InvalidArgumentError(absl::StrCat(where, ": game_idx: missing or not an integer (NDH)"));
      }
      r.game = e["game_idx"].get<int>();
    }
    raws.push_back(std::move(r));
  }
  // Each NDH game's longest history (every instance's is a prefix of it in the CVDN release).
  std::map<int, const Raw*> full;
  for (const Raw& r : raws) {
    if (!r.ndh) continue;
    const Raw*& f = full[r.game];
    if (f == nullptr || r.dialog.size() > f->dialog.size()) f = &r;
  }
  std::map<std::string, EpisodeDialogue> out;
  for (size_t i = 0; i < raws.size(); ++i) {
    const Raw& r = raws[i];
    ++st.lines;
    if (out.count(r.id)) {
      return absl::InvalidArgumentError(absl::StrCat("--references ", path, ": element ", i, ": episode '", r.id, "' again"));
    }
    EpisodeDialogue d{r.id, r.scan, r.target, {}, static_cast<int>(i), false};
    const std::vector<std::pair<bool, std::string>>& turns = r.ndh ? full[r.game]->dialog : r.dialog;
    const size_t from = r.ndh ? r.dialog.size() : 0;
    for (size_t t = from; t < turns.size(); ++t) AddTurn(d.turns, turns[t].first, CleanText(turns[t].second, false), d.cut);
    st.empty += d.turns.empty() ? 1 : 0;
    st.cut += d.cut ? 1 : 0;
    out[r.id] = std::move(d);
  }
  return out;
}

// ---- The study ----

absl::StatusOr<Study> BuildStudy(const StudyOptions& o) {
  if (o.raters < 1 || o.raters > kMaxRaters) {
    return absl::InvalidArgumentError(absl::StrCat("--raters ", o.raters, ": 1 to ", kMaxRaters));
  }
  if (o.per_rater < 0) return absl::InvalidArgumentError(absl::StrCat("--per-rater ", o.per_rater, ": 0 (every item) or more"));
  if (o.episodes < 0) return absl::InvalidArgumentError(absl::StrCat("--episodes ", o.episodes, ": 0 (all) or more"));
  if (o.history != "" && o.history != "all" && o.history != "last-qa" && o.history != "target") {
    return absl::InvalidArgumentError(absl::StrCat("--history '", o.history, "': all, last-qa or target"));
  }
  Study s;
  s.options = o;
  std::map<std::string, EpisodeDialogue> src[3];
  for (int k : {kA, kB}) {
    absl::StatusOr<std::map<std::string, EpisodeDialogue>> g = LoadGames(o.games[k], o.history, nullptr);
    if (!g.ok()) return g.status();
    src[k] = *std::move(g);
    absl::StatusOr<std::string> bytes = ReadBounded(o.games[k], kMaxGamesFileBytes, "--games");
    if (!bytes.ok()) return bytes.status();
    s.sha256[k] = Sha256Hex(*bytes);
  }
  const bool human = !o.references.empty();
  if (human) {
    absl::StatusOr<std::map<std::string, EpisodeDialogue>> r = LoadReferences(o.references, nullptr);
    if (!r.ok()) return r.status();
    src[kHuman] = *std::move(r);
    absl::StatusOr<std::string> bytes = ReadBounded(o.references, kMaxJsonFileBytes, "--references");
    if (!bytes.ok()) return bytes.status();
    s.sha256[kHuman] = Sha256Hex(*bytes);
  }
  auto skip = [&](const std::string& why) { ++s.skipped[why]; };
  std::vector<std::string> paired;
  for (const auto& [id, a] : src[kA]) {
    auto b = src[kB].find(id);
    if (b == src[kB].end()) {
      skip("no ok game in B");
      continue;
    }
    if (a.scan != b->second.scan || a.target != b->second.target) {
      return absl::InvalidArgumentError(absl::StrCat(
          o.games[kA], ":", a.line, " and ", o.games[kB], ":", b->second.line, ": episode '", id, "' is ", a.scan, "/",
          a.target, " in one and ", b->second.scan, "/", b->second.target, " in the other: games of different episode files"));
    }
    if (a.turns.empty() || b->second.turns.empty()) {
      skip(a.turns.empty() ? "no dialogue in A" : "no dialogue in B");
      continue;
    }
    if (human) {
      auto h = src[kHuman].find(id);
      if (h == src[kHuman].end()) {
        skip("not in --references");
        continue;
      }
      if (h->second.scan != a.scan || h->second.target != a.target) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--references ", o.references, ": element ", h->second.line, ": episode '", id, "' is ", h->second.scan, "/",
            h->second.target, " there and ", a.scan, "/", a.target, " in ", o.games[kA], ":", a.line,
            ": not the file these games were played from"));
      }
      if (h->second.turns.empty()) {
        skip("no human dialogue after the episode's start");
        continue;
      }
    }
    paired.push_back(id);
  }
  for (const auto& [id, b] : src[kB]) {
    if (!src[kA].count(id)) skip("no ok game in A");
  }
  if (paired.empty()) {
    return absl::FailedPreconditionError(absl::StrCat("--games ", o.games[kA], " ", o.games[kB],
                                                      ": no episode has an ok game with a dialogue in both", human ? " and a human dialogue in --references" : ""));
  }
  std::mt19937_64 rng(Mix(o.seed ^ 0x5eed));
  if (o.episodes > 0 && static_cast<size_t>(o.episodes) < paired.size()) {
    Shuffle(paired, rng);
    for (size_t i = static_cast<size_t>(o.episodes); i < paired.size(); ++i) skip("not drawn (--episodes)");
    paired.resize(static_cast<size_t>(o.episodes));
  }
  std::sort(paired.begin(), paired.end(), [](const std::string& x, const std::string& y) {
    int64_t a = 0, b = 0;
    if (absl::SimpleAtoi(x, &a) && absl::SimpleAtoi(y, &b)) return a < b;
    return x < y;
  });
  for (const std::string& id : paired) {
    StudyEpisode e;
    e.id = id;
    e.target = src[kA][id].target;
    for (int k = 0; k < (human ? 3 : 2); ++k) {
      s.cut += src[k][id].cut ? 1 : 0;
      for (const Turn& t : src[k][id].turns) e.dialogues[k].push_back({t.navigator, o.lowercase ? CleanText(t.text, true) : t.text});
    }
    const int ep = static_cast<int>(s.episodes.size());
    s.episodes.push_back(std::move(e));
    s.items.push_back({ep, {kA, kB}});
    if (human) {
      s.items.push_back({ep, {kA, kHuman}});
      s.items.push_back({ep, {kB, kHuman}});
    }
  }
  if (s.items.size() > static_cast<size_t>(kMaxItems)) {
    return absl::ResourceExhaustedError(absl::StrCat(s.items.size(), " items, more than ", kMaxItems, ": draw fewer with --episodes"));
  }
  const int m = static_cast<int>(s.items.size());
  s.per_rater = o.per_rater == 0 || o.per_rater > m ? m : o.per_rater;
  s.host_token = RandomToken();
  if (absl::Status g = GrowRaters(s, o.raters); !g.ok()) return g;
  return s;
}

absl::Status GrowRaters(Study& s, int raters) {
  if (raters < static_cast<int>(s.raters.size())) {
    return absl::InvalidArgumentError(absl::StrCat("--raters ", raters, ": the study has ", s.raters.size(),
                                                   " already (raters are added, never removed)"));
  }
  if (raters > kMaxRaters) return absl::InvalidArgumentError(absl::StrCat("--raters ", raters, ": at most ", kMaxRaters));
  const std::vector<int> deck = Deck(s);
  for (int r = static_cast<int>(s.raters.size()); r < raters; ++r) s.raters.push_back(Deal(s, deck, r));
  s.options.raters = raters;
  return absl::OkStatus();
}

std::string StudyToJson(const Study& s) {
  json j;
  j["version"] = s.version;
  const StudyOptions& o = s.options;
  j["options"] = {{"games", {o.games[0], o.games[1]}}, {"references", o.references}, {"history", o.history},
                  {"raters", o.raters},  {"per_rater", o.per_rater},  {"episodes", o.episodes},
                  {"seed", o.seed},      {"lowercase", o.lowercase}};
  j["sha256"] = {{"A", s.sha256[0]}, {"B", s.sha256[1]}, {"human", s.sha256[2]}};
  j["host_token"] = s.host_token;
  j["per_rater"] = s.per_rater;
  j["skipped"] = s.skipped;
  j["cut_dialogues"] = s.cut;
  json eps = json::array();
  for (const StudyEpisode& e : s.episodes) {
    eps.push_back({{"id", e.id}, {"target", e.target},
                   {"dialogues", {{"A", TurnsJson(e.dialogues[0])}, {"B", TurnsJson(e.dialogues[1])},
                                  {"human", TurnsJson(e.dialogues[2])}}}});
  }
  j["episodes"] = eps;
  json items = json::array();
  for (const Item& it : s.items) items.push_back({{"episode", it.episode}, {"pair", {SourceLabel(it.pair[0]), SourceLabel(it.pair[1])}}});
  j["items"] = items;
  json raters = json::array();
  for (const Rater& r : s.raters) {
    json swapped = json::array();
    for (bool b : r.swapped) swapped.push_back(b ? 1 : 0);
    raters.push_back({{"seat", r.seat}, {"token", r.token}, {"items", r.items}, {"swapped", swapped}});
  }
  j["raters"] = raters;
  return j.dump(1) + "\n";
}

absl::StatusOr<Study> StudyFromJson(const std::string& text, const std::string& path) {
  json j = json::parse(text, nullptr, false);
  auto bad = [&](const std::string& what) { return absl::InvalidArgumentError(absl::StrCat(path, ": ", what)); };
  if (!j.is_object()) return bad("not a JSON object (a navchat human rate study)");
  try {
    Study s;
    s.version = j.at("version").get<int>();
    if (s.version != 1) return bad(absl::StrCat("version ", s.version, ": this navchat reads version 1"));
    const json& o = j.at("options");
    s.options.games[0] = o.at("games").at(0).get<std::string>();
    s.options.games[1] = o.at("games").at(1).get<std::string>();
    s.options.references = o.at("references").get<std::string>();
    s.options.history = o.at("history").get<std::string>();
    s.options.raters = o.at("raters").get<int>();
    s.options.per_rater = o.at("per_rater").get<int>();
    s.options.episodes = o.at("episodes").get<int>();
    s.options.seed = o.at("seed").get<uint64_t>();
    s.options.lowercase = o.at("lowercase").get<bool>();
    s.sha256[0] = j.at("sha256").at("A").get<std::string>();
    s.sha256[1] = j.at("sha256").at("B").get<std::string>();
    s.sha256[2] = j.at("sha256").at("human").get<std::string>();
    s.host_token = j.at("host_token").get<std::string>();
    s.per_rater = j.at("per_rater").get<int>();
    s.skipped = j.at("skipped").get<std::map<std::string, int>>();
    s.cut = j.value("cut_dialogues", 0);
    for (const json& e : j.at("episodes")) {
      StudyEpisode ep;
      ep.id = e.at("id").get<std::string>();
      ep.target = e.at("target").get<std::string>();
      for (int k : {kA, kB, kHuman}) {
        absl::StatusOr<std::vector<Turn>> t =
            TurnsFromJson(e.at("dialogues").at(SourceLabel(k)), absl::StrCat(path, ": episode '", ep.id, "'"));
        if (!t.ok()) return t.status();
        ep.dialogues[k] = *std::move(t);
      }
      s.episodes.push_back(std::move(ep));
    }
    for (const json& it : j.at("items")) {
      Item item;
      item.episode = it.at("episode").get<int>();
      item.pair[0] = ParseSource(it.at("pair").at(0));
      item.pair[1] = ParseSource(it.at("pair").at(1));
      if (item.episode < 0 || item.episode >= static_cast<int>(s.episodes.size()) || item.pair[0] < 0 || item.pair[1] < 0 ||
          item.pair[0] >= item.pair[1]) {
        return bad(absl::StrCat("items[", s.items.size(), "]: not an episode and a pair of sources"));
      }
      s.items.push_back(item);
    }
    for (const json& r : j.at("raters")) {
      Rater rater;
      rater.seat = r.at("seat").get<std::string>();
      rater.token = r.at("token").get<std::string>();
      rater.items = r.at("items").get<std::vector<int>>();
      for (const json& b : r.at("swapped")) rater.swapped.push_back(b.get<int>() != 0);
      if (rater.items.size() != rater.swapped.size() || rater.token.size() < 32) {
        return bad(absl::StrCat("rater ", rater.seat, ": items and swapped differ in length, or no token"));
      }
      for (int i : rater.items) {
        if (i < 0 || i >= static_cast<int>(s.items.size())) return bad(absl::StrCat("rater ", rater.seat, ": item ", i, " is not in items"));
      }
      s.raters.push_back(std::move(rater));
    }
    return s;
  } catch (const json::exception& e) {
    return bad(absl::StrCat("not a study this navchat wrote (", e.what(), ")"));
  }
}

// ---- Judgements ----

std::string JudgementLine(const Judgement& j) {
  return Dump(json{{"rater", j.rater},
                   {"position", j.position},
                   {"episode", j.episode},
                   {"pair", {SourceLabel(j.pair[0]), SourceLabel(j.pair[1])}},
                   {"shown", {SourceLabel(j.shown[0]), SourceLabel(j.shown[1])}},
                   {"grammatical", SourceLabel(j.grammatical)},
                   {"fluent", SourceLabel(j.fluent)},
                   {"time", j.time}});
}

absl::StatusOr<std::vector<Judgement>> LoadJudgements(const std::string& path, const Study& study, bool repair,
                                                      size_t* dropped) {
  if (dropped) *dropped = 0;
  std::vector<Judgement> out;
  if (::access(path.c_str(), F_OK) != 0) return out;
  absl::StatusOr<std::string> text = ReadBounded(path, kMaxJsonFileBytes, "judgements");
  if (!text.ok()) return text.status();
  size_t whole = text->rfind('\n');
  whole = whole == std::string::npos ? 0 : whole + 1;
  if (whole < text->size()) {
    if (dropped) *dropped = text->size() - whole;
    if (repair && ::truncate(path.c_str(), static_cast<off_t>(whole)) != 0) {
      return absl::PermissionDeniedError(absl::StrCat(path, ": cannot cut its half-written last line (", std::strerror(errno), ")"));
    }
  }
  std::map<std::string, int> rater_of;
  for (size_t r = 0; r < study.raters.size(); ++r) rater_of[study.raters[r].seat] = static_cast<int>(r);
  std::map<std::string, int> next;  // rater -> the position its next judgement has
  size_t pos = 0;
  int n = 0;
  while (pos < whole) {
    const size_t end = text->find('\n', pos);
    const absl::string_view line(text->data() + pos, end - pos);
    pos = end + 1;
    ++n;
    if (absl::StripAsciiWhitespace(line).empty()) continue;
    const std::string where = absl::StrCat(path, ":", n);
    json j = json::parse(line.begin(), line.end(), nullptr, false);
    if (!j.is_object()) return absl::InvalidArgumentError(absl::StrCat(where, ": not a JSON object"));
    Judgement g;
    g.line = n;
    try {
      g.rater = j.at("rater").get<std::string>();
      const json& position = j.at("position");
      // An integer as written: get<int> would wrap 2^32 + 1 round to an accepted 1.
      if (!position.is_number_integer() || position.get<int64_t>() < 1 || position.get<int64_t>() > 1'000'000) {
        return absl::InvalidArgumentError(absl::StrCat(where, ": position: ", position.dump(), ", expected an integer from 1"));
      }
      g.position = static_cast<int>(position.get<int64_t>());
      g.episode = j.at("episode").get<std::string>();
      for (int k : {0, 1}) {
        g.pair[k] = ParseSource(j.at("pair").at(k));
        g.shown[k] = ParseSource(j.at("shown").at(k));
      }
      g.grammatical = ParseSource(j.at("grammatical"));
      g.fluent = ParseSource(j.at("fluent"));
      g.time = j.at("time").get<std::string>();
    } catch (const json::exception& e) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": not a judgement (", e.what(), ")"));
    }
    auto r = rater_of.find(g.rater);
    if (r == rater_of.end()) return absl::InvalidArgumentError(absl::StrCat(where, ": rater '", g.rater, "' is not in the study"));
    const Rater& rater = study.raters[r->second];
    int& expect = next.emplace(g.rater, 1).first->second;
    if (g.position < expect) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": ", g.rater, "'s position ", g.position, " is judged twice"));
    }
    if (g.position != expect || g.position > static_cast<int>(rater.items.size())) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": ", g.rater, "'s position ", g.position, " out of order (", expect, " is next)"));
    }
    const Item& item = study.items[rater.items[g.position - 1]];
    const bool swapped = rater.swapped[g.position - 1];
    const int shown0 = item.pair[swapped ? 1 : 0], shown1 = item.pair[swapped ? 0 : 1];
    auto in_pair = [&](int s) { return s == -1 || s == item.pair[0] || s == item.pair[1]; };
    if (g.episode != study.episodes[item.episode].id || g.pair[0] != item.pair[0] || g.pair[1] != item.pair[1] ||
        g.shown[0] != shown0 || g.shown[1] != shown1 || !in_pair(g.grammatical) || !in_pair(g.fluent) ||
        g.grammatical == -2 || g.fluent == -2) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": not ", g.rater, "'s item ", g.position, " of this study (episode, pair, order or answer)"));
    }
    ++expect;
    out.push_back(std::move(g));
  }
  return out;
}

absl::Status AppendLine(const std::string& path, const std::string& line) {
  const std::string data = line + "\n";
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0600);
  if (fd < 0) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot open for appending (", std::strerror(errno), ")"));
  struct stat st;
  const off_t before = ::fstat(fd, &st) == 0 ? st.st_size : -1;
  ssize_t n;
  do {
    n = ::write(fd, data.data(), data.size());
  } while (n < 0 && errno == EINTR);
  const bool whole = n == static_cast<ssize_t>(data.size());
  if (!whole && before >= 0) (void)::ftruncate(fd, before);
  const bool synced = ::fsync(fd) == 0;
  ::close(fd);
  if (!whole) return absl::DataLossError(absl::StrCat(path, ": short write (", std::strerror(errno), ")"));
  if (!synced) return absl::DataLossError(absl::StrCat(path, ": fsync failed (", std::strerror(errno), ")"));
  return absl::OkStatus();
}

// ---- Figures ----

Proportion Wilson(int k, int n) {
  Proportion p;
  p.k = k;
  p.n = n;
  if (n <= 0) return p;
  const double z = 1.959963984540054, z2 = z * z, nn = n, phat = k / nn;
  const double centre = (phat + z2 / (2 * nn)) / (1 + z2 / nn);
  const double half = z / (1 + z2 / nn) * std::sqrt(phat * (1 - phat) / nn + z2 / (4 * nn * nn));
  p.p = phat;
  p.lo = std::max(0.0, centre - half);
  p.hi = std::min(1.0, centre + half);
  return p;
}

std::vector<PairSummary> Summarize(const Study& study, const std::vector<Judgement>& judgements) {
  std::vector<PairSummary> out;
  const bool human = !study.options.references.empty();
  std::vector<std::pair<int, int>> pairs = {{kA, kB}};
  if (human) {
    pairs.push_back({kHuman, kA});
    pairs.push_back({kHuman, kB});
  }
  for (auto [x, y] : pairs) {
    for (const char* q : {"grammatical", "fluent"}) {
      PairSummary s;
      s.x = x;
      s.y = y;
      s.question = q;
      for (const Judgement& j : judgements) {
        if (!((j.pair[0] == x && j.pair[1] == y) || (j.pair[0] == y && j.pair[1] == x))) continue;
        const int v = s.question == "grammatical" ? j.grammatical : j.fluent;
        ++s.n;
        if (v == x) ++s.x_better;
        else if (v == y) ++s.y_better;
        else ++s.equal;
      }
      s.x_at_least_y = Wilson(s.x_better + s.equal, s.n);
      s.y_at_least_x = Wilson(s.y_better + s.equal, s.n);
      out.push_back(s);
    }
  }
  return out;
}

// ---- The server ----

namespace {

struct ServeOptions {
  std::string dir, host = "127.0.0.1";
  int port = 8090;
  std::vector<std::string> allowed_hosts;
  std::string tls_cert, tls_key, tls_client_ca;
};

class RateServer {
 public:
  RateServer(Study study, std::vector<Judgement> done, ServeOptions o)
      : study_(std::move(study)), o_(std::move(o)), judgements_path_(o_.dir + "/judgements.jsonl") {
    done_.assign(study_.raters.size(), 0);
    last_.assign(study_.raters.size(), "");
    for (size_t r = 0; r < study_.raters.size(); ++r) by_digest_[Digest(study_.raters[r].token)] = static_cast<int>(r);
    for (const Judgement& j : done) {
      for (size_t r = 0; r < study_.raters.size(); ++r) {
        if (study_.raters[r].seat == j.rater) {
          done_[r] = j.position;
          last_[r] = j.time;
        }
      }
    }
    judged_ = static_cast<int>(done.size());
  }

  absl::Status Start() {
    rpc::HttpFrontOptions f;
    f.name = "navchat human rate";
    f.host = o_.host;
    f.port = o_.port;
    f.allowed_hosts = o_.allowed_hosts;
    f.tls_cert_file = o_.tls_cert;
    f.tls_key_file = o_.tls_key;
    f.tls_client_ca_file = o_.tls_client_ca;
    f.max_head_bytes = 8 * 1024;
    f.max_body_bytes = 1024;  // a judgement is ~60 bytes
    f.request_deadline = absl::Seconds(10);
    f.max_connections = 256;
    f.workers = 8;
    f.max_waiting = 64;
    front_ = std::make_unique<rpc::HttpFront>(std::move(f));
    Routes();
    if (absl::Status st = front_->Start(); !st.ok()) {
      if (st.code() == absl::StatusCode::kUnavailable) {
        return absl::UnavailableError(absl::StrCat("--listen ", o_.host, ":", o_.port, ": cannot listen there (in use?)"));
      }
      return st;
    }
    return absl::OkStatus();
  }
  void Stop() {
    if (front_) front_->Stop();
  }
  int port() const { return front_->port(); }

 private:
  static void Error(httplib::Response& res, int status, const std::string& message) {
    res.status = status;
    res.set_header("Cache-Control", "no-store");
    res.set_content(Dump(json{{"error", message}}), "application/json");
  }
  static void Json(httplib::Response& res, const json& j) {
    res.set_header("Cache-Control", "no-store");
    res.set_content(Dump(j), "application/json");
  }
  bool Host(const httplib::Request& req, httplib::Response& res) {
    const std::string given = req.get_param_value("host");
    const std::string& want = study_.host_token;
    if (given.size() != want.size() || CRYPTO_memcmp(given.data(), want.data(), given.size()) != 0) {
      Error(res, 403, "host: not this study's host token (use the host link navchat human rate printed)");
      return false;
    }
    return true;
  }
  int Seat(const httplib::Request& req, httplib::Response& res) {
    auto it = by_digest_.find(Digest(req.get_param_value("seat")));
    if (it == by_digest_.end()) {
      Error(res, 403, "seat: no rater of this study has this link");
      return -1;
    }
    return it->second;
  }

  // What rater `r` sees now: progress and the next item's two dialogues (no source, no episode id).
  json ItemJson(int r) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    const Rater& rater = study_.raters[r];
    const int total = static_cast<int>(rater.items.size());
    json out = {{"seat", rater.seat}, {"done", done_[r]}, {"total", total}, {"item", nullptr}};
    if (done_[r] >= total) return out;
    const Item& item = study_.items[rater.items[done_[r]]];
    const StudyEpisode& e = study_.episodes[item.episode];
    const bool swapped = rater.swapped[done_[r]];
    out["item"] = {{"n", done_[r] + 1},
                   {"target", e.target},
                   {"dialogues", {TurnsJson(e.dialogues[item.pair[swapped ? 1 : 0]]),
                                  TurnsJson(e.dialogues[item.pair[swapped ? 0 : 1]])}}};
    return out;
  }

  // {"item": N, "grammatical": "1"|"2"|"equal", "fluent": ...}: the shown position (1 left, 2 right).
  struct Answer {
    int item = 0, grammatical = 0, fluent = 0;  // 0 equal, 1 first, 2 second
  };
  static absl::StatusOr<Answer> ParseAnswer(const std::string& body) {
    json j = json::parse(body, nullptr, false);
    if (!j.is_object()) return absl::InvalidArgumentError("body: not a JSON object");
    Answer a;
    bool seen[3] = {false, false, false};
    for (const auto& [key, v] : j.items()) {
      if (key == "item") {
        if (!v.is_number_integer() || v.get<int64_t>() < 1 || v.get<int64_t>() > kMaxItems) {
          return absl::InvalidArgumentError(absl::StrCat("item: an integer from 1 to ", kMaxItems));
        }
        a.item = static_cast<int>(v.get<int64_t>());
        seen[0] = true;
      } else if (key == "grammatical" || key == "fluent") {
        if (!v.is_string() || (v != "1" && v != "2" && v != "equal")) {
          return absl::InvalidArgumentError(absl::StrCat(key, ": \"1\", \"2\" or \"equal\""));
        }
        const int x = v == "equal" ? 0 : v == "1" ? 1 : 2;
        (key == "grammatical" ? a.grammatical : a.fluent) = x;
        seen[key == "grammatical" ? 1 : 2] = true;
      } else {
        return absl::InvalidArgumentError(absl::StrCat("body: unknown field '", key.substr(0, 40), "'"));
      }
    }
    for (int k = 0; k < 3; ++k) {
      if (!seen[k]) return absl::InvalidArgumentError(absl::StrCat(k == 0 ? "item" : k == 1 ? "grammatical" : "fluent", ": missing"));
    }
    return a;
  }

  void Routes() {
    httplib::Server& http = front_->routes();
    http.Get("/", [](const httplib::Request&, httplib::Response& res) {
      res.set_header("Content-Security-Policy",
                     "default-src 'self'; img-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; "
                     "form-action 'self'");
      res.set_header("Cache-Control", "no-store");
      res.set_content(kRatePageHtml, "text/html; charset=utf-8");
    });
    http.Get("/app.js", [](const httplib::Request&, httplib::Response& res) {
      res.set_content(kRatePageJs, "text/javascript; charset=utf-8");
    });
    http.Get("/app.css", [](const httplib::Request&, httplib::Response& res) {
      res.set_content(kRatePageCss, "text/css; charset=utf-8");
    });
    http.Get("/api/item", [this](const httplib::Request& req, httplib::Response& res) {
      const int r = Seat(req, res);
      if (r < 0) return;
      absl::MutexLock lock(&mu_);
      Json(res, ItemJson(r));
    });
    http.Post("/api/judge", [this](const httplib::Request& req, httplib::Response& res) {
      const int r = Seat(req, res);
      if (r < 0) return;
      absl::StatusOr<Answer> a = ParseAnswer(req.body);
      if (!a.ok()) return Error(res, 400, std::string(a.status().message()));
      absl::MutexLock lock(&mu_);
      const Rater& rater = study_.raters[r];
      const int total = static_cast<int>(rater.items.size());
      if (a->item <= done_[r]) return Error(res, 409, absl::StrCat("item ", a->item, " is judged already"));
      if (a->item != done_[r] + 1 || a->item > total) {
        return Error(res, 409, absl::StrCat("item ", a->item, " is not the one shown (", done_[r] + 1, " of ", total, ")"));
      }
      const Item& item = study_.items[rater.items[done_[r]]];
      const bool swapped = rater.swapped[done_[r]];
      Judgement j;
      j.rater = rater.seat;
      j.position = a->item;
      j.episode = study_.episodes[item.episode].id;
      j.pair[0] = item.pair[0];
      j.pair[1] = item.pair[1];
      j.shown[0] = item.pair[swapped ? 1 : 0];
      j.shown[1] = item.pair[swapped ? 0 : 1];
      j.grammatical = a->grammatical == 0 ? -1 : j.shown[a->grammatical - 1];
      j.fluent = a->fluent == 0 ? -1 : j.shown[a->fluent - 1];
      j.time = absl::FormatTime("%Y-%m-%dT%H:%M:%E3SZ", absl::Now(), absl::UTCTimeZone());
      // Written (and synced) before the rater hears it is kept: a kill before this leaves the item to judge.
      if (absl::Status st = AppendLine(judgements_path_, JudgementLine(j)); !st.ok()) {
        std::fprintf(stderr, "navchat human rate: %s\n", std::string(st.message()).c_str());
        return Error(res, 500, "the judgement could not be written: it is not kept; try again");
      }
      ++done_[r];
      ++judged_;
      last_[r] = j.time;
      Json(res, {{"ok", true}, {"done", done_[r]}, {"total", total}});
    });
    http.Get("/api/study", [this](const httplib::Request& req, httplib::Response& res) {
      if (!Host(req, res)) return;
      absl::MutexLock lock(&mu_);
      json raters = json::array();
      for (size_t r = 0; r < study_.raters.size(); ++r) {
        const Rater& rater = study_.raters[r];
        raters.push_back({{"seat", rater.seat},
                          {"link", absl::StrCat("/?seat=", rater.token)},
                          {"done", done_[r]},
                          {"total", rater.items.size()},
                          {"last", last_[r]}});
      }
      Json(res, {{"episodes", study_.episodes.size()},
                 {"items", study_.items.size()},
                 {"per_rater", study_.per_rater},
                 {"judgements", judged_},
                 {"raters", raters}});
    });
  }

  Study study_;
  ServeOptions o_;
  std::string judgements_path_;
  absl::flat_hash_map<std::string, int> by_digest_;  // SHA-256 of a rater token -> rater
  std::unique_ptr<rpc::HttpFront> front_;
  absl::Mutex mu_;
  std::vector<int> done_ ABSL_GUARDED_BY(mu_);        // judged positions per rater (the next is done + 1)
  std::vector<std::string> last_ ABSL_GUARDED_BY(mu_);
  int judged_ ABSL_GUARDED_BY(mu_) = 0;
};

int Fail(const absl::Status& status) {
  std::cerr << "navchat human rate: " << status.message() << '\n';
  return 1;
}

struct RateFlags {
  std::vector<std::string> games;
  std::string references, history, study;
  int raters = 2, per_rater = 0, episodes = 0;
  uint64_t seed = 0;
  bool lowercase = false, summary = false;
  std::string listen = "127.0.0.1:8090";
  std::string tls_cert, tls_key, tls_client_ca;
  std::vector<std::string> allowed_hosts;
  // Which were given (a resumed study keeps its own unless they are).
  bool given_raters = false, given_per_rater = false, given_episodes = false, given_seed = false, given_history = false,
       given_lowercase = false, given_references = false;
};

json ProportionJson(const Proportion& p) {
  auto pct = [](double x) { return std::round(x * 1000) / 10; };
  return {{"k", p.k}, {"n", p.n}, {"percent", pct(p.p)}, {"ci95", {pct(p.lo), pct(p.hi)}}};
}

int RunSummary(const RateFlags& f, const Study& study) {
  size_t dropped = 0;
  absl::StatusOr<std::vector<Judgement>> js = LoadJudgements(f.study + "/judgements.jsonl", study, false, &dropped);
  if (!js.ok()) return Fail(js.status());
  json per_rater = json::object();
  for (const Rater& r : study.raters) per_rater[r.seat] = 0;
  for (const Judgement& j : *js) per_rater[j.rater] = per_rater[j.rater].get<int>() + 1;
  json sources = {{"A", study.options.games[0]}, {"B", study.options.games[1]}};
  if (!study.options.references.empty()) sources["human"] = study.options.references;
  std::cout << Dump(json{{"study", f.study},
                         {"sources", sources},
                         {"episodes", study.episodes.size()},
                         {"items", study.items.size()},
                         {"judgements", js->size()},
                         {"per_rater", per_rater},
                         {"interval", "Wilson score, 95 %"}})
            << std::endl;
  for (const PairSummary& s : Summarize(study, *js)) {
    const std::string x = SourceLabel(s.x), y = SourceLabel(s.y);
    auto sentence = [&](const std::string& a, const std::string& b, const Proportion& p) {
      return absl::StrFormat("%s is equally or more %s than %s in %.1f %% of %d judgements (95 %% Wilson interval %.1f-%.1f %%)",
                             a, s.question, b, p.p * 100, p.n, p.lo * 100, p.hi * 100);
    };
    std::cout << Dump(json{{"pair", absl::StrCat(x, " vs ", y)},
                           {"question", s.question},
                           {"judgements", s.n},
                           {absl::StrCat(x, "_better"), s.x_better},
                           {absl::StrCat(y, "_better"), s.y_better},
                           {"equal", s.equal},
                           {absl::StrCat(x, "_at_least_", y), ProportionJson(s.x_at_least_y)},
                           {absl::StrCat(y, "_at_least_", x), ProportionJson(s.y_at_least_x)},
                           {"text", s.n == 0 ? absl::StrCat(x, " vs ", y, ": no judgements yet")
                                             : absl::StrCat(sentence(x, y, s.x_at_least_y), "; ",
                                                            sentence(y, x, s.y_at_least_x))}})
              << std::endl;
  }
  return 0;
}

// One server per study (two would each append judgements the other does not know of): an exclusive lock
// on DIR/serve.lock, held until the process ends.
absl::Status LockStudy(const std::string& dir) {
  if (::mkdir(dir.c_str(), 0700) != 0 && errno != EEXIST) {
    return absl::PermissionDeniedError(absl::StrCat("--study ", dir, ": cannot make the folder (", std::strerror(errno), ")"));
  }
  const std::string path = dir + "/serve.lock";
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0 || ::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    if (fd >= 0) ::close(fd);
    return absl::FailedPreconditionError(
        absl::StrCat("--study ", dir, ": another navchat human rate serves this study (", path, " is locked)"));
  }
  return absl::OkStatus();  // the descriptor stays open: the lock lasts as long as this process
}

// The study in `f.study`: read (and checked against the flags given), or built and written.
absl::StatusOr<Study> OpenStudy(const RateFlags& f, bool* created) {
  const std::string path = f.study + "/study.json";
  *created = false;
  if (::access(path.c_str(), F_OK) == 0) {
    absl::StatusOr<std::string> text = ReadBounded(path, kMaxJsonFileBytes, "--study");
    if (!text.ok()) return text.status();
    absl::StatusOr<Study> s = StudyFromJson(*text, path);
    if (!s.ok()) return s.status();
    auto differs = [&](const std::string& what) {
      return absl::FailedPreconditionError(absl::StrCat(
          path, " was made with other ", what, ": resume it without them (navchat human rate --study ", f.study,
          ") or start another study in a new --study folder"));
    };
    if (!f.games.empty()) {
      for (int k : {kA, kB}) {
        absl::StatusOr<std::string> bytes = ReadBounded(f.games[k], kMaxGamesFileBytes, "--games");
        if (!bytes.ok()) return bytes.status();
        if (Sha256Hex(*bytes) != s->sha256[k]) {
          return differs(absl::StrCat("--games (", f.games[k], " is not the ", SourceLabel(k), " file it was made from)"));
        }
      }
    }
    if (f.given_references) {
      if (s->options.references.empty() != f.references.empty()) return differs("--references");
      absl::StatusOr<std::string> bytes = ReadBounded(f.references, kMaxJsonFileBytes, "--references");
      if (!bytes.ok()) return bytes.status();
      if (Sha256Hex(*bytes) != s->sha256[kHuman]) return differs("--references (the file's bytes differ)");
    }
    if (f.given_per_rater && f.per_rater != s->options.per_rater) return differs("--per-rater");
    if (f.given_episodes && f.episodes != s->options.episodes) return differs("--episodes");
    if (f.given_seed && f.seed != s->options.seed) return differs("--seed");
    if (f.given_history && f.history != s->options.history) return differs("--history");
    if (f.given_lowercase && f.lowercase != s->options.lowercase) return differs("--lowercase");
    if (f.given_raters && f.raters != static_cast<int>(s->raters.size())) {
      if (absl::Status g = GrowRaters(*s, f.raters); !g.ok()) return g;
      if (f.summary) return differs("--raters (add raters when serving, not with --summary)");
    }
    if (f.summary) return s;
    if (absl::Status l = LockStudy(f.study); !l.ok()) return l;
    // Read before the lock: a server that held it until now may have rewritten study.json (more raters)
    // since, and this copy would go back over it.
    absl::StatusOr<std::string> locked = ReadBounded(path, kMaxJsonFileBytes, "--study");
    if (!locked.ok()) return locked.status();
    if (*locked != *text) {
      return absl::FailedPreconditionError(
          absl::StrCat(path, ": rewritten by another navchat human rate while this one started: run again to resume it"));
    }
    if (f.given_raters) {
      if (absl::Status w = WriteWhole(path, StudyToJson(*s), 0600); !w.ok()) return w;
    }
    return s;
  }
  if (f.summary) return absl::NotFoundError(absl::StrCat("--study ", f.study, ": no study.json there"));
  if (f.games.size() != 2) {
    return absl::InvalidArgumentError(absl::StrCat("--games A.jsonl B.jsonl: two navchat eval games.jsonl files, to start the study in ", f.study));
  }
  StudyOptions o;
  o.games[0] = f.games[0];
  o.games[1] = f.games[1];
  o.references = f.references;
  o.history = f.history;
  o.raters = f.raters;
  o.per_rater = f.per_rater;
  o.episodes = f.episodes;
  o.lowercase = f.lowercase;
  o.seed = f.given_seed ? f.seed : (static_cast<uint64_t>(std::random_device{}()) << 32) ^ std::random_device{}();
  absl::StatusOr<Study> s = BuildStudy(o);
  if (!s.ok()) return s.status();
  if (absl::Status l = LockStudy(f.study); !l.ok()) return l;
  if (::access(path.c_str(), F_OK) == 0) {
    return absl::FailedPreconditionError(absl::StrCat(path, ": made by another navchat human rate meanwhile: run again to resume it"));
  }
  if (::access((f.study + "/judgements.jsonl").c_str(), F_OK) == 0) {
    return absl::FailedPreconditionError(absl::StrCat("--study ", f.study, ": judgements.jsonl is there without study.json: "
                                                      "not a folder to start a study in"));
  }
  if (absl::Status w = WriteWhole(path, StudyToJson(*s), 0600); !w.ok()) return w;
  *created = true;
  return s;
}

int Run(const RateFlags& f) {
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  if (!f.games.empty() && f.games.size() != 2) {
    return Fail(absl::InvalidArgumentError(absl::StrCat("--games: two files (A and B), not ", f.games.size())));
  }
  bool created = false;
  absl::StatusOr<Study> study = OpenStudy(f, &created);
  if (!study.ok()) return Fail(study.status());
  if (f.summary) return RunSummary(f, *study);

  ServeOptions o;
  o.dir = f.study;
  const size_t colon = f.listen.rfind(':');
  if (colon == std::string::npos || !absl::SimpleAtoi(f.listen.substr(colon + 1), &o.port)) {
    return Fail(absl::InvalidArgumentError(absl::StrCat("--listen '", f.listen, "': expected HOST:PORT")));
  }
  o.host = f.listen.substr(0, colon);
  o.tls_cert = f.tls_cert;
  o.tls_key = f.tls_key;
  o.tls_client_ca = f.tls_client_ca;
  o.allowed_hosts = rpc::LoopbackHosts();
  if (o.host != "0.0.0.0" && o.host != "::" && o.host != "[::]" && !o.host.empty()) {
    o.allowed_hosts.push_back(absl::AsciiStrToLower(o.host));
  }
  for (const std::string& h : f.allowed_hosts) {
    if (h.empty() || h.find_first_of(" /:@") != std::string::npos) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--allowed-hosts '", h, "': a host name or address, no port")));
    }
    o.allowed_hosts.push_back(absl::AsciiStrToLower(h));
  }
  size_t dropped = 0;
  absl::StatusOr<std::vector<Judgement>> done = LoadJudgements(f.study + "/judgements.jsonl", *study, true, &dropped);
  if (!done.ok()) return Fail(done.status());
  if (dropped > 0) {
    std::cerr << "navchat human rate: " << f.study << "/judgements.jsonl: a half-written last line (" << dropped
              << " bytes, never acknowledged to its rater) cut; that item is shown again\n";
  }
  const Study& s = *study;
  int identical = 0;
  for (const Item& it : s.items) {
    const StudyEpisode& e = s.episodes[it.episode];
    auto same = [](const std::vector<Turn>& a, const std::vector<Turn>& b) {
      return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](const Turn& x, const Turn& y) {
               return x.navigator == y.navigator && x.text == y.text;
             });
    };
    identical += same(e.dialogues[it.pair[0]], e.dialogues[it.pair[1]]) ? 1 : 0;
  }
  const int judged = static_cast<int>(done->size());
  std::vector<int> dealt(s.items.size(), 0);  // how many raters judge each item
  for (const Rater& r : s.raters) {
    for (int i : r.items) ++dealt[i];
  }
  const auto [fewest, most] = std::minmax_element(dealt.begin(), dealt.end());
  RateServer server(*study, *std::move(done), o);
  if (absl::Status st = server.Start(); !st.ok()) return Fail(st);
  const std::string base = absl::StrCat(o.tls_cert.empty() ? "http://" : "https://", o.host, ":", server.port());
  json raters = json::array();
  for (const Rater& r : s.raters) raters.push_back({{"seat", r.seat}, {"link", absl::StrCat(base, "/?seat=", r.token)}});
  std::cout << Dump(json{{"listening", absl::StrCat(o.host, ":", server.port())},
                         {"host", absl::StrCat(base, "/?host=", s.host_token)},
                         {"study", f.study},
                         {"created", created},
                         {"episodes", s.episodes.size()},
                         {"items", s.items.size()},
                         {"identical_pairs", identical},
                         {"per_rater", s.per_rater},
                         {"raters_per_item", {{"min", *fewest}, {"max", *most}}},
                         {"cut_dialogues", s.cut},
                         {"judgements", judged},
                         {"skipped", s.skipped},
                         {"raters", raters}})
            << std::endl;
  std::cerr << "navchat human rate: give each rater their link (the host link lists them, with progress); Ctrl-C stops\n";
  int sig = 0;
  sigwait(&stop, &sig);
  std::cerr << "navchat human rate: stopping (every judgement acknowledged is in judgements.jsonl)\n";
  server.Stop();
  return 0;
}

}  // namespace
}  // namespace rate

void AddRateCommand(CLI::App* human, std::function<int()>* run) {
  auto f = std::make_shared<rate::RateFlags>();
  auto* cmd = human->add_subcommand(
      "rate", "People judge two models' dialogues of the same episodes side by side, blind (docs/rating.md)");
  cmd->add_option("--games", f->games, "A.jsonl B.jsonl: the two models' navchat eval games.jsonl (to start a study)")
      ->expected(2);
  auto* refs = cmd->add_option("--references", f->references,
                               "a CVDN or NDH file with the episodes' human dialogues: adds them as a third dialogue");
  cmd->add_option("--study", f->study, "the study's folder: study.json and judgements.jsonl (made, or resumed)")->required();
  auto* hist = cmd->add_option("--history", f->history, "the games' history condition: all | last-qa | target (default: the files' only one)");
  auto* raters = cmd->add_option("--raters", f->raters, "rater links (seats r1..rN); more can be added when resuming")->capture_default_str();
  auto* per = cmd->add_option("--per-rater", f->per_rater, "items each rater judges (0: every item)")->capture_default_str();
  auto* eps = cmd->add_option("--episodes", f->episodes, "at most this many paired episodes, drawn at random (0: all)")->capture_default_str();
  auto* seed = cmd->add_option("--seed", f->seed, "draws, decks, orders (default: a random one, kept in study.json)");
  auto* lower = cmd->add_flag("--lowercase", f->lowercase, "show every dialogue lower-cased, so case does not tell the sources apart");
  cmd->add_flag("--summary", f->summary, "print the figures (equally or more grammatical/fluent, 95 % Wilson intervals) and exit");
  cmd->add_option("--listen", f->listen, "HOST:PORT of the page")->capture_default_str();
  cmd->add_option("--tls-cert", f->tls_cert, "PEM certificate chain: serve the page over HTTPS only");
  cmd->add_option("--tls-key", f->tls_key, "PEM private key of --tls-cert");
  cmd->add_option("--tls-client-ca", f->tls_client_ca, "PEM CA: raters' browsers must present a certificate it signed");
  cmd->add_option("--allowed-hosts", f->allowed_hosts,
                  "host names (or addresses) the page answers to besides loopback and the --listen host")
      ->delimiter(',');
  cmd->callback([f, run, refs, hist, raters, per, eps, seed, lower] {
    f->given_references = refs->count() > 0;
    f->given_history = hist->count() > 0;
    f->given_raters = raters->count() > 0;
    f->given_per_rater = per->count() > 0;
    f->given_episodes = eps->count() > 0;
    f->given_seed = seed->count() > 0;
    f->given_lowercase = lower->count() > 0;
    *run = [f] { return rate::Run(*f); };
  });
}

}  // namespace navchat::clients
