#pragma once
// The recorder's storage (rosbag2's "storage" plugin): one MCAP recording file
// (common/mcap; the layout in docs/recording.md). A file starts with every topic's schema
// (the IDL text) and channel (the topics read), metadata "recording" (software, host,
// domain, mode, label, run, part, compression) and the context it opens in (the newest
// message of each state topic and the last control messages, with their own times). A
// run's file gets metadata "run" (the spec and clock) and the attachment
// "configuration.yaml" once the run is announced, metadata "summary" before it closes.
//
// What to record where and when (per run, manual, rotation, the total size) is the
// recorder's policy (recorder.hpp); this is only the file. Every write throws on an I/O
// error; abandon() then leaves the file readable up to its last complete chunk.
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "idl/nanomracPubSubTypes.h"
#include "intake.hpp"
#include "mcap/mcap.hpp"

namespace nanomrac::services {

class RecordingFile {
 public:
  struct Header {
    std::string host;
    int domain = 0;
    bool manual = false;
    std::string label;        // manual recordings
    std::uint64_t run_id = 0;  // a run's recording
    int part = 1;             // rotation: -partNN from 2
    std::uint64_t started_ns = 0;  // wall clock (ns since the epoch)
  };
  /// A new file's path in `directory`: "run-NNNNNN-<UTC>" or "<label>-<UTC>", then
  /// "-partNN", and "-2", "-3" … rather than an existing name.
  static std::string new_path(const std::string& directory, const Header& header);
  /// Creates the file at `path` and writes its start: schemas, channels, metadata
  /// "recording", the context messages. Throws on an I/O error (the partial file abandoned).
  RecordingFile(std::string path, const mcap::WriterOptions& options, const std::vector<RecordedTopic>& topics,
                const Header& header, const std::vector<const RecordedItem*>& context);
  RecordingFile(const RecordingFile&) = delete;
  RecordingFile& operator=(const RecordingFile&) = delete;

  void write(const RecordedItem& it);
  /// Metadata "run" and the run's configuration as the attachment "configuration.yaml".
  void write_run(const msg::RunInfo& r);
  /// Metadata "summary" (the RunSummary).
  void write_summary(const msg::RunSummary& m);
  /// The run's notes as the lab wrote them (the gateway's nanomrac/run/notes): metadata "notes".
  void write_notes(const msg::RunNotes& n);
  void flush_if_due(std::chrono::steady_clock::time_point now) { w_->flush_if_due(now); }
  void close() { w_->close(); }
  /// After an I/O error: abandons the file; the messages still readable in it.
  std::uint64_t abandon();

  [[nodiscard]] const std::string& path() const { return path_; }
  [[nodiscard]] bool is_open() const { return w_->is_open(); }
  [[nodiscard]] std::uint64_t bytes_written() const { return w_->bytes_written(); }
  /// Messages written, the context ones included.
  [[nodiscard]] std::uint64_t messages() const { return messages_; }

 private:
  std::string path_;
  std::unique_ptr<mcap::Writer> w_;
  std::uint64_t messages_ = 0;
};

/// "2026-12-21T23:40:00Z" (compact: "20261221T234000Z") of ns since the epoch.
std::string utc_stamp(std::uint64_t ns, bool compact);
/// ns since the epoch, now.
std::uint64_t wall_ns();
/// A double with all its digits ("%.17g").
std::string fmt_double(double v);

}  // namespace nanomrac::services
