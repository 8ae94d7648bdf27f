#include "clients/data_commands.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "nlohmann/json.hpp"
#include "openssl/evp.h"
// Last: <resolv.h>, which httplib includes, defines _res.
#include <httplib.h>

namespace navchat::clients {
namespace data {
extern const char kManifestJson[];
}  // namespace data

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kExitError = 1;
constexpr int kAttempts = 3;  // per download, each resuming where the last one stopped
const char* const kGroups[] = {"graphs", "cvdn", "ndh"};

struct Source {
  std::string split, repo, commit, upstream_path, sha256;
  int64_t size = 0;
};

struct Entry {
  std::string path, group, sha256, repo, commit, upstream_path, derive;
  int64_t size = 0;
  std::vector<Source> sources;  // derive == "splits": the scene lists it is built from
};

struct Manifest {
  std::string base;
  std::vector<Entry> files;
};

absl::StatusOr<Manifest> ParseManifest(const std::string& text, const std::string& name) {
  Manifest m;
  try {
    const json j = json::parse(text);
    if (j.at("format").get<int>() != 1) return absl::InvalidArgumentError(name + ": unknown manifest format");
    m.base = j.at("base").get<std::string>();
    for (const json& f : j.at("files")) {
      Entry e;
      e.path = f.at("path");
      e.group = f.at("group");
      e.sha256 = f.at("sha256");
      e.size = f.at("size");
      e.repo = f.value("repo", "");
      e.commit = f.value("commit", "");
      e.upstream_path = f.value("upstream_path", "");
      e.derive = f.value("derive", "");
      for (const json& s : f.value("sources", json::array())) {
        e.sources.push_back({s.at("split"), s.at("repo"), s.at("commit"), s.at("upstream_path"), s.at("sha256"),
                             s.at("size")});
      }
      if (e.path.empty() || e.path.front() == '/' || e.path.find("..") != std::string::npos) {
        return absl::InvalidArgumentError(absl::StrCat(name, ": bad path '", e.path, "'"));
      }
      m.files.push_back(std::move(e));
    }
  } catch (const std::exception& ex) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", ex.what()));
  }
  return m;
}

absl::StatusOr<Manifest> LoadManifest(const std::string& path) {
  if (path.empty()) return ParseManifest(data::kManifestJson, "built-in manifest");
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(path + ": cannot open the manifest");
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseManifest(ss.str(), path);
}

std::string Hex(const unsigned char* d, unsigned n) {
  static const char* kHex = "0123456789abcdef";
  std::string out;
  for (unsigned i = 0; i < n; ++i) {
    out += kHex[d[i] >> 4];
    out += kHex[d[i] & 15];
  }
  return out;
}

std::string Sha256(const std::string& bytes) {
  unsigned char d[EVP_MAX_MD_SIZE];
  unsigned n = 0;
  EVP_Digest(bytes.data(), bytes.size(), d, &n, EVP_sha256(), nullptr);
  return Hex(d, n);
}

struct FileDigest {
  std::string sha256;
  int64_t size = 0;
};

absl::StatusOr<FileDigest> DigestFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(path + ": missing");
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr);
  std::vector<char> buf(1 << 20);
  FileDigest out;
  while (in) {
    in.read(buf.data(), buf.size());
    EVP_DigestUpdate(ctx, buf.data(), in.gcount());
    out.size += in.gcount();
  }
  unsigned char d[EVP_MAX_MD_SIZE];
  unsigned n = 0;
  EVP_DigestFinal_ex(ctx, d, &n);
  EVP_MD_CTX_free(ctx);
  out.sha256 = Hex(d, n);
  return out;
}

// "expected sha256 X (N bytes), got Y (M bytes)" when they differ, else "".
std::string Mismatch(const std::string& want_sha, int64_t want_size, const FileDigest& got) {
  if (got.sha256 == want_sha && got.size == want_size) return "";
  return absl::StrCat("expected sha256 ", want_sha, " (", want_size, " bytes), got ", got.sha256, " (", got.size,
                      " bytes)");
}

absl::Status FsyncPath(const std::string& path, bool directory) {
  const int fd = open(path.c_str(), directory ? O_RDONLY | O_DIRECTORY : O_RDONLY);
  if (fd < 0) return absl::InternalError(absl::StrCat(path, ": cannot open to sync: ", std::strerror(errno)));
  const int rc = fsync(fd);
  close(fd);
  if (rc != 0) return absl::InternalError(absl::StrCat(path, ": fsync: ", std::strerror(errno)));
  return absl::OkStatus();
}

// Writes bytes to TMP, syncs it, renames it over DEST and syncs the folder.
absl::Status WriteAtomically(const std::string& dest, const std::string& bytes) {
  const std::string tmp = absl::StrCat(dest, ".tmp.", getpid());
  const int fd = open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) return absl::InternalError(absl::StrCat(tmp, ": cannot create: ", std::strerror(errno)));
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t w = write(fd, bytes.data() + done, bytes.size() - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      close(fd);
      unlink(tmp.c_str());
      return absl::InternalError(absl::StrCat(tmp, ": write: ", std::strerror(errno)));
    }
    done += w;
  }
  if (fsync(fd) != 0 || close(fd) != 0) {
    unlink(tmp.c_str());
    return absl::InternalError(absl::StrCat(tmp, ": fsync: ", std::strerror(errno)));
  }
  if (rename(tmp.c_str(), dest.c_str()) != 0) {
    unlink(tmp.c_str());
    return absl::InternalError(absl::StrCat(dest, ": rename: ", std::strerror(errno)));
  }
  return FsyncPath(fs::path(dest).parent_path().string(), true);
}

absl::Status RenameAtomically(const std::string& from, const std::string& dest) {
  if (absl::Status st = FsyncPath(from, false); !st.ok()) return st;
  if (rename(from.c_str(), dest.c_str()) != 0) {
    return absl::InternalError(absl::StrCat(dest, ": rename: ", std::strerror(errno)));
  }
  return FsyncPath(fs::path(dest).parent_path().string(), true);
}

struct Base {
  std::string origin;  // scheme://host[:port]
  std::string prefix;  // path under it, no trailing slash
};

absl::StatusOr<Base> ParseBase(std::string url) {
  while (!url.empty() && url.back() == '/') url.pop_back();
  const size_t scheme = url.find("://");
  if (scheme == std::string::npos || (url.rfind("http://", 0) != 0 && url.rfind("https://", 0) != 0)) {
    return absl::InvalidArgumentError(absl::StrCat("--mirror '", url, "': not an http:// or https:// URL"));
  }
  const size_t slash = url.find('/', scheme + 3);
  if (slash == std::string::npos) return Base{url, ""};
  return Base{url.substr(0, slash), url.substr(slash)};
}

std::string UpstreamPath(const std::string& repo, const std::string& commit, const std::string& path) {
  return absl::StrCat("/", repo, "/", commit, "/", path);
}

// Streams URL into PART, resuming from PART's size with a Range request (a server that answers 200 instead
// restarts it). Returns once the transfer ends; the caller checks the bytes.
absl::Status DownloadOnce(const Base& base, const std::string& path, const std::string& part,
                          const std::string& ca_cert) {
  const std::string url = base.origin + base.prefix + path;
  std::error_code ec;
  const int64_t have = fs::exists(part, ec) ? static_cast<int64_t>(fs::file_size(part, ec)) : 0;
  const int fd = open(part.c_str(), O_WRONLY | O_CREAT, 0644);
  if (fd < 0) return absl::InternalError(absl::StrCat(part, ": cannot create: ", std::strerror(errno)));
  httplib::Client cli(base.origin);
  cli.set_follow_location(true);
  cli.set_connection_timeout(15);
  cli.set_read_timeout(60);
  // HTTPS: the server's certificate is verified (httplib's default) against Debian's CA bundle.
  const std::string bundle = ca_cert.empty() ? "/etc/ssl/certs/ca-certificates.crt" : ca_cert;
  if (base.origin.rfind("https://", 0) == 0 && fs::exists(bundle, ec)) cli.set_ca_cert_path(bundle.c_str());
  httplib::Headers headers;
  if (have > 0) headers.emplace("Range", absl::StrCat("bytes=", have, "-"));
  int status = 0;
  bool write_failed = false;
  auto on_response = [&](const httplib::Response& r) {
    status = r.status;
    if (r.status == 206 && have > 0) {
      lseek(fd, have, SEEK_SET);
      return true;
    }
    if (r.status == 200) {  // the whole file: start again
      if (ftruncate(fd, 0) != 0) write_failed = true;
      lseek(fd, 0, SEEK_SET);
      return !write_failed;
    }
    return false;
  };
  auto on_data = [&](const char* data, size_t n) {
    while (n > 0) {
      const ssize_t w = write(fd, data, n);
      if (w < 0) {
        if (errno == EINTR) continue;
        write_failed = true;
        return false;
      }
      data += w;
      n -= w;
    }
    return true;
  };
  const httplib::Result res = cli.Get(base.prefix + path, headers, on_response, on_data);
  const int sync_rc = fsync(fd);
  close(fd);
  if (write_failed || sync_rc != 0) return absl::InternalError(absl::StrCat(part, ": write failed"));
  if (status == 416) {
    return absl::OutOfRangeError(absl::StrCat(url, ": HTTP 416 for the part already held"));
  }
  if (status != 0 && status != 200 && status != 206) {
    return absl::NotFoundError(absl::StrCat(url, ": HTTP ", status));
  }
  if (!res) {
    return absl::UnavailableError(absl::StrCat(url, ": the transfer failed (httplib: ",
                                               httplib::to_string(res.error()), ") with ", fs::file_size(part, ec),
                                               " bytes held"));
  }
  return absl::OkStatus();
}

struct Options {
  std::string out, only, from, mirror, manifest, ca_cert;
};

absl::StatusOr<std::set<std::string>> ParseOnly(const std::string& only) {
  std::set<std::string> groups;
  if (only.empty()) return std::set<std::string>(std::begin(kGroups), std::end(kGroups));
  for (absl::string_view g : absl::StrSplit(only, ',', absl::SkipEmpty())) {
    if (std::find(std::begin(kGroups), std::end(kGroups), g) == std::end(kGroups)) {
      return absl::InvalidArgumentError(absl::StrCat("--only: unknown group '", g, "' (graphs, cvdn, ndh)"));
    }
    groups.insert(std::string(g));
  }
  return groups;
}

void Print(const json& j) { std::cout << j.dump() << std::endl; }

int Fail(const absl::Status& st) {
  std::cerr << "navchat data: " << st.message() << "\n";
  return kExitError;
}

class Fetcher {
 public:
  Fetcher(Options opt, Base base) : opt_(std::move(opt)), base_(std::move(base)) {}

  // One file: present and checked (skipped), else fetched, imported or derived, checked, then renamed in.
  absl::Status Fetch(const Entry& e, std::string* how) {
    const std::string dest = opt_.out + "/" + e.path;
    std::error_code ec;
    fs::create_directories(fs::path(dest).parent_path(), ec);
    if (ec) return absl::InternalError(absl::StrCat(dest, ": cannot create its folder: ", ec.message()));
    if (auto d = DigestFile(dest); d.ok() && Mismatch(e.sha256, e.size, *d).empty()) {
      *how = "present";
      return absl::OkStatus();
    }
    if (!opt_.from.empty()) {
      *how = "imported";
      return Import(e, dest);
    }
    if (e.derive == "splits") {
      *how = "derived";
      return DeriveSplits(e, dest);
    }
    if (e.derive.empty() && !e.repo.empty()) {
      *how = "downloaded";
      return Download(e, dest);
    }
    return absl::InvalidArgumentError(absl::StrCat(e.path, ": the manifest gives no way to fetch it"));
  }

 private:
  std::string Url(const std::string& repo, const std::string& commit, const std::string& path) const {
    return base_.origin + base_.prefix + UpstreamPath(repo, commit, path);
  }

  absl::Status Import(const Entry& e, const std::string& dest) {
    const std::string src = opt_.from + "/" + e.path;
    std::ifstream in(src, std::ios::binary);
    if (!in) return absl::NotFoundError(absl::StrCat(e.path, ": not in --from ", opt_.from, " (", src, ")"));
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string bytes = ss.str();
    const std::string bad =
        Mismatch(e.sha256, e.size, {Sha256(bytes), static_cast<int64_t>(bytes.size())});
    if (!bad.empty()) return absl::DataLossError(absl::StrCat(e.path, " from ", src, ": ", bad, "; not written"));
    return WriteAtomically(dest, bytes);
  }

  absl::Status Download(const Entry& e, const std::string& dest) {
    const std::string part = dest + ".part";
    const std::string path = UpstreamPath(e.repo, e.commit, e.upstream_path);
    const std::string url = Url(e.repo, e.commit, e.upstream_path);
    std::error_code ec;
    if (fs::exists(part, ec) && static_cast<int64_t>(fs::file_size(part, ec)) > e.size) fs::remove(part, ec);
    absl::Status last;
    int tries = 0;
    for (int attempt = 0; attempt < kAttempts; ++attempt) {
      ++tries;
      const int64_t held = fs::exists(part, ec) ? static_cast<int64_t>(fs::file_size(part, ec)) : 0;
      last = held == e.size ? absl::OkStatus() : DownloadOnce(base_, path, part, opt_.ca_cert);
      if (last.ok()) {
        auto d = DigestFile(part);
        if (!d.ok()) return d.status();
        const std::string bad = Mismatch(e.sha256, e.size, *d);
        if (bad.empty()) return RenameAtomically(part, dest);
        if (d->size < e.size) {  // the server ended early without an error: the next try resumes
          last = absl::UnavailableError(absl::StrCat(url, ": the response ended after ", d->size, " of ", e.size,
                                                     " bytes"));
        } else {
          fs::remove(part, ec);  // wrong bytes: the next try starts from the beginning
          if (held == 0) {       // a whole fresh download that is wrong: refused
            return absl::DataLossError(absl::StrCat(e.path, " from ", url, ": ", bad, "; not written"));
          }
          last = absl::DataLossError(absl::StrCat(e.path, " from ", url, ": ", bad));
        }
      } else if (absl::IsNotFound(last)) {
        break;
      } else if (absl::IsOutOfRange(last)) {
        fs::remove(part, ec);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(200 << attempt));
    }
    const int64_t kept = fs::exists(part, ec) ? static_cast<int64_t>(fs::file_size(part, ec)) : 0;
    if (kept == 0) fs::remove(part, ec);
    return absl::Status(last.code(),
                        absl::StrCat(e.path, ": ", last.message(), " (", tries, tries == 1 ? " try" : " tries",
                                     kept ? absl::StrCat("; the ", kept, " bytes in ", part, " resume next time")
                                          : std::string(), ")"));
  }

  // splits.json: the Matterport3D benchmark scene lists, each sorted, as {"train", "val_unseen", "test"}
  // (json.dump(indent=1) layout).
  absl::Status DeriveSplits(const Entry& e, const std::string& dest) {
    std::string out = "{";
    for (size_t k = 0; k < e.sources.size(); ++k) {
      const Source& s = e.sources[k];
      const std::string url = Url(s.repo, s.commit, s.upstream_path);
      const std::string part = absl::StrCat(dest, ".", s.split, ".part");
      std::error_code ec;
      fs::remove(part, ec);
      absl::Status st;
      for (int attempt = 0; attempt < kAttempts; ++attempt) {
        st = DownloadOnce(base_, UpstreamPath(s.repo, s.commit, s.upstream_path), part, opt_.ca_cert);
        if (st.ok() || absl::IsNotFound(st)) break;
      }
      std::string bytes;
      if (st.ok()) {
        std::ifstream in(part, std::ios::binary);
        std::stringstream ss;
        ss << in.rdbuf();
        bytes = ss.str();
      }
      fs::remove(part, ec);
      if (!st.ok()) return absl::Status(st.code(), absl::StrCat(e.path, ": its source ", s.split, ": ", st.message()));
      const std::string bad = Mismatch(s.sha256, s.size, {Sha256(bytes), static_cast<int64_t>(bytes.size())});
      if (!bad.empty()) {
        return absl::DataLossError(absl::StrCat(e.path, ": its source ", s.split, " from ", url, ": ", bad,
                                                "; not written"));
      }
      std::vector<std::string> scans = absl::StrSplit(bytes, absl::ByAnyChar("\r\n"), absl::SkipWhitespace());
      std::sort(scans.begin(), scans.end());
      absl::StrAppend(&out, k ? ",\n" : "\n", " \"", s.split, "\": [");
      for (size_t i = 0; i < scans.size(); ++i) absl::StrAppend(&out, i ? ",\n" : "\n", "  \"", scans[i], "\"");
      absl::StrAppend(&out, "\n ]");
    }
    out += "\n}";
    const std::string bad = Mismatch(e.sha256, e.size, {Sha256(out), static_cast<int64_t>(out.size())});
    if (!bad.empty()) return absl::DataLossError(absl::StrCat(e.path, " (built from its sources): ", bad));
    return WriteAtomically(dest, out);
  }

  Options opt_;
  Base base_;
};

int RunFetch(const Options& opt) {
  auto manifest = LoadManifest(opt.manifest);
  if (!manifest.ok()) return Fail(manifest.status());
  auto groups = ParseOnly(opt.only);
  if (!groups.ok()) return Fail(groups.status());
  if (!opt.from.empty() && !opt.mirror.empty()) {
    return Fail(absl::InvalidArgumentError("give --from or --mirror, not both"));
  }
  if (!opt.from.empty() && !fs::is_directory(opt.from)) {
    return Fail(absl::NotFoundError(absl::StrCat("--from ", opt.from, ": not a folder")));
  }
  auto base = ParseBase(opt.mirror.empty() ? manifest->base : opt.mirror);
  if (!base.ok()) return Fail(base.status());
  std::error_code ec;
  fs::create_directories(opt.out, ec);
  if (ec) return Fail(absl::InternalError(absl::StrCat("--out ", opt.out, ": ", ec.message())));
  Fetcher fetcher(opt, *base);
  std::map<std::string, int> counts;
  int failed = 0;
  for (const Entry& e : manifest->files) {
    if (!groups->count(e.group)) continue;
    std::string how;
    const absl::Status st = fetcher.Fetch(e, &how);
    if (!st.ok()) {
      ++failed;
      std::cerr << "navchat data fetch: " << st.message() << "\n";
      Print({{"path", e.path}, {"error", std::string(st.message())}});
      continue;
    }
    ++counts[how];
    if (how != "present") Print({{"path", e.path}, {how, e.size}});
  }
  json summary = {{"out", opt.out}, {"failed", failed}};
  for (const auto& [how, n] : counts) summary[how] = n;
  Print({{"summary", summary}});
  return failed ? kExitError : 0;
}

int RunVerify(const std::string& dir, const std::string& only, const std::string& manifest_path) {
  auto manifest = LoadManifest(manifest_path);
  if (!manifest.ok()) return Fail(manifest.status());
  auto groups = ParseOnly(only);
  if (!groups.ok()) return Fail(groups.status());
  if (!fs::is_directory(dir)) {
    std::cerr << DataMissingHint(dir) << "\n";
    return kExitError;
  }
  int ok = 0, bad = 0, missing = 0;
  std::string problems;
  for (const Entry& e : manifest->files) {
    if (!groups->count(e.group)) continue;
    auto d = DigestFile(dir + "/" + e.path);
    if (!d.ok()) {
      ++missing;
      Print({{"path", e.path}, {"error", "missing"}});
      absl::StrAppend(&problems, "navchat data verify: ", dir, "/", e.path, ": missing\n");
      continue;
    }
    const std::string why = Mismatch(e.sha256, e.size, *d);
    if (!why.empty()) {
      ++bad;
      Print({{"path", e.path}, {"error", why}});
      absl::StrAppend(&problems, "navchat data verify: ", dir, "/", e.path, ": ", why, "\n");
      continue;
    }
    ++ok;
  }
  Print({{"summary", {{"dir", dir}, {"verified", ok}, {"mismatched", bad}, {"missing", missing}}}});
  // Nothing of it there: the one line saying how to fetch it; else each missing or changed file.
  std::cerr << (missing > 0 && ok == 0 && bad == 0 ? DataMissingHint(dir) + "\n" : problems);
  return bad + missing ? kExitError : 0;
}

}  // namespace

std::string DataMissingHint(const std::string& dir) {
  return absl::StrCat("real data missing at '", dir, "': run `navchat data fetch --out DIR`, then ",
                      "NAVCHAT_DATA_DIR=DIR cmake -S . -B build (docs/data.md)");
}

void AddDataCommands(CLI::App& app, std::function<int()>* run) {
  CLI::App* data = app.add_subcommand("data", "the real data: fetch it from its upstream repositories, verify it");
  data->require_subcommand(1);
  auto opt = std::make_shared<Options>();
  CLI::App* fetch = data->add_subcommand(
      "fetch", "download the real data root (pinned upstream commits, sha256-checked, atomic, resumable)");
  fetch->add_option("--out", opt->out, "the data root to write (matterport/, cvdn/, ndh/)")->required();
  fetch->add_option("--only", opt->only, "comma-separated groups: graphs,cvdn,ndh (default: all)");
  fetch->add_option("--from", opt->from, "import from a local copy laid out as a data root, with the same checks");
  fetch->add_option("--mirror", opt->mirror,
                    "base URL laid out like raw.githubusercontent.com (OWNER/REPO/COMMIT/PATH) in place of upstream");
  fetch->add_option("--manifest", opt->manifest, "a manifest file instead of the built-in one");
  fetch->add_option("--ca-cert", opt->ca_cert,
                    "CA certificates (PEM) for an https mirror (default: /etc/ssl/certs/ca-certificates.crt)");
  fetch->callback([run, opt] { *run = [opt] { return RunFetch(*opt); }; });

  auto vdir = std::make_shared<std::string>();
  CLI::App* verify = data->add_subcommand("verify", "check a data root's files against the manifest's sha256");
  verify->add_option("dir", *vdir, "the data root")->required();
  verify->add_option("--only", opt->only, "comma-separated groups: graphs,cvdn,ndh (default: all)");
  verify->add_option("--manifest", opt->manifest, "a manifest file instead of the built-in one");
  verify->callback([run, opt, vdir] { *run = [opt, vdir] { return RunVerify(*vdir, opt->only, opt->manifest); }; });
}

}  // namespace navchat::clients
