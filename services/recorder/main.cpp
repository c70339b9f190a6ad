// mrac-recorder: every nanomrac topic into MCAP files (recorder.hpp), a long-running
// service until SIGINT/SIGTERM (then every open file is closed with its summary).
// --config gives only the process's settings (dds); the rest are flags.
#include <csignal>

#include "recorder.hpp"
#include "service_main.hpp"

int main(int argc, char** argv) {
  namespace ns = nanomrac::services;
  ns::RecorderOptions o;
  std::string compression = "zstd", policy = "stop";
  std::size_t chunk_kib = o.writer.chunk_size / 1024;
  long flush_ms = o.writer.flush_interval.count(), linger_ms = o.linger.count();
  double max_file_mb = 0, max_total_mb = 0;
  bool no_sync = false, no_per_run = false;
  ns::Daemon d{"mrac-recorder", "mrac-recorder — records the nanomrac DDS topics to MCAP (docs/recording.md)",
               {"mrac-loop", "mrac-estimator"}};
  d.add_options = [&](CLI::App& app) {
    app.add_option("--dir", o.directory, "directory of the recordings (created if missing)")->capture_default_str();
    app.add_option("--compression", compression, "chunk compression: zstd | lz4 | none")->capture_default_str();
    app.add_option("--zstd-level", o.writer.zstd_level, "zstd level [1, 19]")->capture_default_str();
    app.add_option("--chunk-kib", chunk_kib, "a chunk ends at this many KiB of messages [1, 262144]")->capture_default_str();
    app.add_option("--flush-ms", flush_ms, "the longest a message waits before its chunk is written [10, 60000]")
        ->capture_default_str();
    app.add_flag("--no-sync", no_sync, "no fdatasync after each chunk (a killed process still loses nothing written)");
    app.add_flag("--no-per-run", no_per_run, "no file per run: manual recordings only (gateway / mrac ctl)");
    app.add_flag("--include-daq", o.include_daq, "also the lockstep DAQ topics (80 000 messages/s)");
    app.add_option("--max-file-mb", max_file_mb, "rotate a file beyond this size (0: never)")->capture_default_str();
    app.add_option("--max-file-s", o.max_file_s, "rotate a file after this long (0: never)")->capture_default_str();
    app.add_option("--max-total-mb", max_total_mb, "limit of all .mcap files in --dir (0: none)")->capture_default_str();
    app.add_option("--total-policy", policy, "at the total limit: stop | delete-oldest")->capture_default_str();
    app.add_option("--linger-ms", linger_ms, "a run's file stays open this long after its summary")->capture_default_str();
  };
  d.check = [&](const nanomrac::config::ServiceConfig& cfg) {
    o.writer.compression = nanomrac::mcap::parse_compression(compression);
    o.total_policy = ns::parse_total_policy(policy);
    if (max_file_mb < 0) throw std::invalid_argument("--max-file-mb " + std::to_string(max_file_mb) + " is negative");
    if (max_total_mb < 0) throw std::invalid_argument("--max-total-mb " + std::to_string(max_total_mb) + " is negative");
    if (linger_ms < 0 || linger_ms > 600000)
      throw std::invalid_argument("--linger-ms " + std::to_string(linger_ms) + " is out of range [0, 600000]");
    o.writer.chunk_size = chunk_kib * 1024;
    o.writer.flush_interval = std::chrono::milliseconds(flush_ms);
    o.writer.sync = !no_sync;
    o.per_run = !no_per_run;
    o.max_file_bytes = static_cast<std::uint64_t>(max_file_mb * 1048576.0);
    o.max_total_bytes = static_cast<std::uint64_t>(max_total_mb * 1048576.0);
    o.linger = std::chrono::milliseconds(linger_ms);
    o.domain = cfg.dds.domain;
    ns::validate(o);
  };
  return ns::daemon_main(argc, argv, d, [&](nanomrac::dds::Participant& part, const nanomrac::config::ServiceConfig&) {
    // A file size limit (ulimit -f) gives EFBIG, reported like a full disk, not a kill.
    std::signal(SIGXFSZ, SIG_IGN);
    return std::make_unique<ns::Recorder>(part, o);
  });
}
