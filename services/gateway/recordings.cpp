#include "recordings.hpp"

#include <fstream>

#include <sys/stat.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <set>
#include <stdexcept>

#include "mcap/mcap.hpp"

namespace nanomrac::gateway {

namespace fs = std::filesystem;

namespace {

constexpr std::string_view kPrefix = "recordings/";
constexpr std::string_view kExt = ".mcap";

std::string shown(const std::string& s) {
  std::string out;
  for (char c : s.substr(0, 80)) out += (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) ? '?' : c;
  return s.size() > 80 ? out + "..." : out;
}

bool ends_with(const std::string& s, std::string_view e) {
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

std::int64_t to_ns(const struct timespec& t) {
  return static_cast<std::int64_t>(t.tv_sec) * 1000000000LL + static_cast<std::int64_t>(t.tv_nsec);
}

std::optional<RecordingFile> stat_file(const std::string& dir, const std::string& name) {
  struct stat st {};
  if (::lstat((fs::path(dir) / name).c_str(), &st) != 0 || !S_ISREG(st.st_mode)) return std::nullopt;
  return RecordingFile{name, static_cast<std::uint64_t>(st.st_size), to_ns(st.st_mtim)};
}

bool listed(const std::string& name) { return !name.empty() && name[0] != '.' && ends_with(name, kExt) && name.size() > kExt.size(); }

}  // namespace

std::string parse_recording_name(const std::string& name, const std::string& field) {
  const std::string what = field + " = '" + shown(name) + "'";
  if (name.compare(0, kPrefix.size(), kPrefix) != 0 || name.size() == kPrefix.size())
    throw std::invalid_argument(what + " is not a recording name (recordings/{file_name}, e.g. recordings/run-000001-"
                                       "20250101T120000Z.mcap)");
  const std::string file = name.substr(kPrefix.size());
  if (file.find('/') != std::string::npos || file.find('\\') != std::string::npos)
    throw std::invalid_argument(what + ": a recording is a file of the recordings directory (no '/' after recordings/)");
  if (file.find("..") != std::string::npos) throw std::invalid_argument(what + ": '..' is not allowed in a recording name");
  if (std::any_of(file.begin(), file.end(), [](unsigned char c) { return c < 0x20 || c == 0x7f; }))
    throw std::invalid_argument(what + ": control characters are not allowed in a recording name");
  if (file.size() > 255) throw std::invalid_argument(field + ": a file name of " + std::to_string(file.size()) +
                                                     " characters is longer than 255");
  if (!listed(file)) throw std::invalid_argument(what + ": not the name of an .mcap file (recordings/{file_name}.mcap)");
  return file;
}

std::string check_recording_label(const std::string& label, const std::string& field, const std::string& empty_means) {
  if (label.empty()) return empty_means;
  const bool ok = label.size() <= 48 && std::all_of(label.begin(), label.end(), [](unsigned char c) {
                    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
                           c == '-';
                  });
  if (!ok)
    throw std::invalid_argument(field + " = '" + shown(label) +
                                "': at most 48 characters of A-Z, a-z, 0-9, '_' and '-' (\"\": manual)");
  return label;
}

namespace {
// Each *.mcap word of a text: [begin, end) with `slash` the position after its last '/'.
struct Word {
  std::size_t begin, end, slash;
};
std::vector<Word> mcap_words(const std::string& t) {
  std::vector<Word> out;
  for (std::size_t at = t.find(kExt); at != std::string::npos; at = t.find(kExt, at + kExt.size())) {
    const std::size_t end = at + kExt.size();
    if (end < t.size() && (std::isalnum(static_cast<unsigned char>(t[end])) || t[end] == '_')) continue;
    std::size_t b = at;
    while (b > 0 && t[b - 1] != ' ' && t[b - 1] != '\'' && t[b - 1] != '"' && t[b - 1] != '(' && t[b - 1] != ',') --b;
    const std::size_t last = t.rfind('/', at);
    out.push_back({b, end, last != std::string::npos && last >= b ? last + 1 : b});
  }
  return out;
}
}  // namespace

std::string strip_directories(const std::string& text) {
  std::string out;
  std::size_t from = 0;
  for (const Word& w : mcap_words(text)) {
    out.append(text, from, w.begin - from);
    out.append(text, w.slash, w.end - w.slash);
    from = w.end;
  }
  out.append(text, from, std::string::npos);
  return out;
}

std::vector<std::string> mcap_file_names(const std::string& text) {
  std::vector<std::string> out;
  for (const Word& w : mcap_words(text))
    if (w.end > w.slash + kExt.size()) out.push_back(text.substr(w.slash, w.end - w.slash));
  return out;
}

RecordingStore::RecordingStore(std::string directory) : dir_(std::move(directory)) {}

std::string RecordingStore::path_of(const std::string& file_name) const { return (fs::path(dir_) / file_name).string(); }

std::vector<RecordingFile> RecordingStore::list() {
  std::vector<RecordingFile> out;
  std::error_code ec;
  if (!fs::exists(dir_, ec)) {
    std::lock_guard lk(mu_);
    cache_.clear();
    return out;
  }
  fs::directory_iterator it(dir_, ec);
  if (ec) throw std::runtime_error("cannot read the recordings directory: " + ec.message());
  for (const fs::directory_iterator end; it != end; it.increment(ec)) {
    if (ec) throw std::runtime_error("cannot read the recordings directory: " + ec.message());
    const std::string name = it->path().filename().string();
    if (!listed(name)) continue;
    if (auto f = stat_file(dir_, name)) out.push_back(std::move(*f));
  }
  if (ec) throw std::runtime_error("cannot read the recordings directory: " + ec.message());
  std::sort(out.begin(), out.end(), [](const RecordingFile& a, const RecordingFile& b) {
    return a.mtime_ns != b.mtime_ns ? a.mtime_ns > b.mtime_ns : a.file_name > b.file_name;
  });
  std::set<std::string> present;
  for (const auto& f : out) present.insert(f.file_name);
  std::lock_guard lk(mu_);
  for (auto c = cache_.begin(); c != cache_.end();) c = present.count(c->first) ? std::next(c) : cache_.erase(c);
  return out;
}

std::optional<RecordingFile> RecordingStore::stat(const std::string& file_name) const {
  if (!listed(file_name)) return std::nullopt;
  return stat_file(dir_, file_name);
}

std::size_t RecordingStore::cached() const {
  std::lock_guard lk(mu_);
  return cache_.size();
}

std::uint64_t RecordingStore::scans() const {
  std::lock_guard lk(mu_);
  return scans_;
}

bool RecordingStore::written_recently(const RecordingFile& f) {
  const auto now = std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch());
  return now.count() - f.mtime_ns < std::chrono::duration_cast<std::chrono::nanoseconds>(kWriting).count();
}

namespace {
// The file's last 8 bytes are MCAP's magic: the writer has closed it (footer written).
bool ends_closed(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in.seekg(-static_cast<std::streamoff>(mcap::kMagic.size()), std::ios::end)) return false;
  char tail[8] = {};
  in.read(tail, sizeof tail);
  return in.gcount() == static_cast<std::streamsize>(sizeof tail) && std::string_view(tail, sizeof tail) == mcap::kMagic;
}
}  // namespace

RecordingInfo RecordingStore::describe(const RecordingFile& f) {
  {
    std::lock_guard lk(mu_);
    if (auto it = cache_.find(f.file_name); it != cache_.end())
      if (it->second.info.file.size == f.size && it->second.info.file.mtime_ns == f.mtime_ns) return it->second.info;
  }
  // Being written: modified within kWriting and not closed (its tail read only then). Read
  // whole only once it is not.
  const bool writing = written_recently(f) && !ends_closed(path_of(f.file_name));
  if (writing) {
    std::lock_guard lk(mu_);
    if (auto it = cache_.find(f.file_name); it != cache_.end() && it->second.head_only) {
      RecordingInfo r = it->second.info;  // what its head said, with the size and time it has now
      r.file = f;
      return r;
    }
  }
  // Read without the lock: a large file takes a while, other calls need not wait for it.
  RecordingInfo r;
  r.file = f;
  r.rmse_um = std::numeric_limits<double>::quiet_NaN();
  try {
    const mcap::Reader reader(path_of(f.file_name), writing ? kHeadBytes : UINT64_MAX);
    const mcap::Scan& s = reader.scan();
    r.complete = s.has_summary;
    r.message_count = writing ? 0 : s.statistics.message_count;
    if (!writing && s.statistics.message_count > 0) {
      r.start_ns = static_cast<std::int64_t>(s.statistics.message_start_time);
      r.end_ns = static_cast<std::int64_t>(s.statistics.message_end_time);
    }
    auto get = [](const mcap::Metadata& m, const char* key) {
      const auto it = m.entries.find(key);
      return it == m.entries.end() ? std::string() : it->second;
    };
    for (const mcap::Metadata& m : s.metadata) {
      if (m.name == "recording") {
        r.mode = get(m, "mode");
        r.label = get(m, "label");
        r.started_utc = get(m, "started_utc");
        r.run_id = std::strtoull(get(m, "run_id").c_str(), nullptr, 10);
      } else if (m.name == "notes") {
        r.sample = get(m, "sample");
        r.operator_name = get(m, "operator");
        r.tags = get(m, "tags");
        r.preset = get(m, "preset");
        r.notes_revision = static_cast<std::uint32_t>(std::strtoul(get(m, "revision").c_str(), nullptr, 10));
      } else if (m.name == "summary") {
        r.end = get(m, "end");
        const std::string v = get(m, "rmse_um");
        if (!v.empty()) r.rmse_um = std::strtod(v.c_str(), nullptr);
      }
    }
    if (!s.problems.empty() && !writing) r.problem = strip_directories(s.problems.front());  // (its head ends mid-record)
  } catch (const std::exception& e) {
    r.problem = strip_directories(e.what());
  }
  // A file the recorder closed between the listing's stat and this read is complete now, with
  // its summary: its size and time are those of now (final: a closed recording is not written
  // again), not the listing's (a loaded run listed a complete recording with the size it had
  // before its summary was written).
  if (r.complete)
    if (auto now = stat_file(dir_, f.file_name)) r.file = std::move(*now);
  std::lock_guard lk(mu_);
  if (!writing) ++scans_;
  if (cache_.size() >= kCacheEntries && cache_.count(f.file_name) == 0) cache_.erase(cache_.begin());
  cache_[f.file_name] = Cached{r, writing};
  return r;
}

}  // namespace nanomrac::gateway
