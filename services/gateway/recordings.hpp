#pragma once
// The gateway's view of mrac-recorder's directory (--recordings): the .mcap files in it,
// described from their MCAP records (common/mcap: metadata "recording" and "summary", the
// statistics, whether the summary section is there), cached by (name, size, mtime) so
// that a repeated list reads nothing again. Resource names are recordings/{file_name}:
// one file of that directory, never a path (parse_recording_name refuses '/', '..' and
// anything that is not *.mcap). No gRPC here (lab_service.cpp maps it onto the API).

#include <cstdint>
#include <chrono>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace nanomrac::gateway {

/// "recordings/{file_name}" -> file_name; throws std::invalid_argument naming `field`.
std::string parse_recording_name(const std::string& name, const std::string& field);
inline std::string recording_name(const std::string& file_name) { return "recordings/" + file_name; }

/// A manual recording's label: at most 48 characters of A-Z a-z 0-9 _ -; "" -> "manual"
/// (empty_means: what "" stands for, returned as is). Throws std::invalid_argument naming `field`.
std::string check_recording_label(const std::string& label, const std::string& field, const std::string& empty_means);

/// The recorder's replies name files by their path: the same text with every *.mcap path
/// reduced to its file name (the gateway's answers never show the server's directories).
std::string strip_directories(const std::string& text);
/// The file names of the *.mcap files a text names, in order.
std::vector<std::string> mcap_file_names(const std::string& text);

struct RecordingFile {
  std::string file_name;
  std::uint64_t size = 0;
  std::int64_t mtime_ns = 0;  // since the epoch
};

struct RecordingInfo {
  RecordingFile file;
  bool complete = false;  // MCAP summary and footer present
  std::uint64_t run_id = 0;
  std::string mode, label, started_utc, end;
  double rmse_um = 0.0;  // NaN when the file has no summary metadata
  // Its run's notes as the file keeps them (metadata "notes": the revision at its close).
  std::string sample, operator_name, tags, preset;
  std::uint32_t notes_revision = 0;
  std::uint64_t message_count = 0;
  std::int64_t start_ns = 0, end_ns = 0;
  std::string problem;  // "" none
};

class RecordingStore {
 public:
  static constexpr std::size_t kCacheEntries = 20000;
  /// "" = none configured.
  explicit RecordingStore(std::string directory);

  [[nodiscard]] bool configured() const { return !dir_.empty(); }
  [[nodiscard]] const std::string& directory() const { return dir_; }

  /// The regular *.mcap files of the directory (symbolic links and hidden files are not
  /// listed), newest (last modified) first; none when the directory does not exist (yet).
  /// Throws std::runtime_error when it cannot be read. Forgets cached files no longer there.
  [[nodiscard]] std::vector<RecordingFile> list();
  /// One file (nullopt: not there, or not a regular file).
  [[nodiscard]] std::optional<RecordingFile> stat(const std::string& file_name) const;
  /// Reads the file's records (once per name, size and mtime). A recording still being
  /// written (not closed — the file does not end with MCAP's closing magic — and modified
  /// within kWriting) is not read whole: its first kHeadBytes only, once, for its metadata
  /// (mode, label, run, start), and its message count and times stay 0 until it is closed or
  /// idle (reading a growing file whole at every listing cost the gateway a third of a core
  /// with a few web panels open during a long run, and its memory). Never throws: a file that
  /// cannot be read says why in `problem`.
  [[nodiscard]] RecordingInfo describe(const RecordingFile& f);
  static constexpr std::chrono::seconds kWriting{5};
  /// Modified within kWriting (with no summary yet: being written).
  [[nodiscard]] static bool written_recently(const RecordingFile& f);
  static constexpr std::uint64_t kHeadBytes = 1 << 20;
  [[nodiscard]] std::string path_of(const std::string& file_name) const;
  [[nodiscard]] std::size_t cached() const;
  /// Files read whole so far (describe's).
  [[nodiscard]] std::uint64_t scans() const;

 private:
  struct Cached {
    RecordingInfo info;
    bool head_only = false;  // read while being written
  };
  std::string dir_;
  mutable std::mutex mu_;
  std::map<std::string, Cached> cache_;  // by file name; valid while size and mtime match
  std::uint64_t scans_ = 0;
};

}  // namespace nanomrac::gateway
