#pragma once
// mrac-recorder: every nanomrac topic of the domain into MCAP files (common/mcap), the
// payloads as they came off the wire (raw_type.hpp), so that the files decode with the
// IDL alone (docs/recording.md gives the layout).
//
// Files: one per run by default — opened when the run is announced (nanomrac/run active)
// or its first data message arrives, closed `linger` after its summary (so the
// estimator's last estimates are in), or `end_timeout` after the run ended without one;
// plus manual recordings (CMD_RECORD_START / CMD_RECORD_STOP with a label), which take
// every message across runs until stopped. A data message (samples, theta_c, estimates,
// DAQ, plant truth: all carry run_id first) goes only to its run's file (and the manual
// ones); every other message goes to every open file. A new file starts with the latest
// message of each state topic and the last commands, replies and audit entries (so it
// says which configuration and commands led to its run), metadata "recording" (software,
// host, directory, domain), "run" (the spec and clock) and the run's configuration as
// the attachment "configuration.yaml"; metadata "summary" (the RunSummary) when it
// closes. Rotation by size or duration continues a file as "-partNN"; a total size limit
// stops recording (policy stop) or deletes the oldest closed recordings (delete-oldest).
//
// Split as rosbag2 splits its recorder and storage: the intake (intake.hpp: DDS readers into
// a bounded queue), the storage (recording_file.hpp: one MCAP file) and, here, the policy —
// which file a message goes to, when a file opens, rotates and closes, the total size — and
// the node: commands and status.
//
// Threads: Fast DDS's listener threads copy each sample into a bounded queue (never
// waiting on the disk); spin_once() on the caller's thread writes, flushes at the
// writer's bounded interval, answers commands and publishes RecorderStatus. An I/O error
// (disk full, directory not writable) stops that file cleanly (mcap::Writer::abandon:
// readable up to its last complete chunk), is reported on the status (state fault, the
// error) and counted as lost messages; nothing else is affected, and the next run tries a
// new file.

#include <chrono>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "intake.hpp"
#include "mcap/mcap.hpp"
#include "recording_file.hpp"
#include "managed_node.hpp"

namespace nanomrac::services {

struct RecorderOptions {
  std::string directory = "recordings";
  mcap::WriterOptions writer;               // compression (zstd), chunk size, flush interval, fdatasync
  bool per_run = true;                      // one file per run
  bool include_daq = false;                 // lockstep DAQ topics (80 000 messages/s; u and y are in the samples)
  std::uint64_t max_file_bytes = 0;         // rotate beyond this (0: never)
  double max_file_s = 0.0;                  // rotate after this long (0: never)
  std::uint64_t max_total_bytes = 0;        // all .mcap files of the directory (0: no limit)
  enum class TotalPolicy { kStop, kDeleteOldest } total_policy = TotalPolicy::kStop;
  std::chrono::milliseconds linger{2000};   // after a run's summary
  std::chrono::milliseconds end_timeout{10000};  // after a run ended without a summary
  std::size_t queue_bytes = 256u << 20;     // DDS -> writer queue; beyond: counted as lost
  std::string host;                         // for the metadata ("" = gethostname)
  int domain = 0;                           // for the metadata
};
/// Throws std::invalid_argument naming the bad value (e.g. "--max-file-mb -1").
void validate(const RecorderOptions& o);
const char* to_string(RecorderOptions::TotalPolicy p) noexcept;
RecorderOptions::TotalPolicy parse_total_policy(const std::string& s);

class Recorder : public ManagedNode {
 public:
  /// Creates the directory if needed (throws naming it when it cannot) and one reader per
  /// topic with the QoS each needs (reliable topics reliably; deploy/dds/profiles.xml).
  Recorder(dds::Participant& part, RecorderOptions options);
  ~Recorder() override;

  /// Writes what arrived (waiting up to max_wait for it), closes and rotates files,
  /// answers commands, publishes the status when due.
  void spin_once(std::chrono::milliseconds max_wait);
  /// Writes what is queued, closes every file with its summary.
  void shutdown();
  /// The error in force, else the state's reason.
  [[nodiscard]] const std::string& reason() const noexcept { return error_.empty() ? reason_ : error_; }

  /// What the status says (for tests driving a recorder in-process).
  [[nodiscard]] msg::RecorderStatus status() const;

  struct Sink;
  using Item = RecordedItem;

 private:
  void handle(Item& it);
  void route(const Item& it, std::uint64_t run_id);
  bool write(Sink& s, const Item& it);  // false: not written (the file failed)
  void fail(Sink& s, const std::string& what);
  Sink* open(bool manual, std::uint64_t run_id, const std::string& label, int part);
  void close(Sink& s, const char* why);
  void roll(Sink& s);
  void annotate_run(Sink& s);
  void finish_due_sinks();
  void command(const msg::Command& c, const std::string& sender);
  void publish_status() override;
  [[nodiscard]] bool total_limit_reached();

  RecorderOptions opt_;
  Intake intake_;
  std::uint16_t ch_command_ = 0, ch_run_ = 0, ch_summary_ = 0, ch_samples_ = 0, ch_notes_ = 0;

  std::vector<std::unique_ptr<Sink>> sinks_;
  std::vector<std::optional<Item>> latest_state_;     // per channel: the newest message of a state topic
  std::deque<Item> control_ring_;                    // the last commands, replies, audit entries
  std::optional<msg::RunInfo> run_info_;             // the newest announcement
  std::optional<msg::RunSummary> last_summary_;
  // The newest revision of each run's notes (nanomrac/run/notes), of the last kNotesKept runs:
  // a run's file gets its run's as metadata "notes" when it closes.
  static constexpr std::size_t kNotesKept = 64;
  std::map<std::uint64_t, msg::RunNotes> notes_;
  std::uint64_t last_closed_run_ = 0;  // (run_id_: the newest run seen)
  // Every message handled is counted once: idle_ (no file wanted it), written_ (in at least
  // one file), write_lost_ (a file wanted it and has not got it: an I/O error, a file that
  // could not be opened, a chunk lost with its file). received = written + lost.
  std::uint64_t handled_ = 0, idle_ = 0;
  std::uint64_t written_ = 0, write_lost_ = 0, bytes_closed_ = 0, files_closed_ = 0;
  std::uint64_t unopened_run_ = 0;  // a run whose file could not be opened: its messages are lost
  std::uint64_t existing_bytes_ = 0;
  std::string error_;
};

}  // namespace nanomrac::services
