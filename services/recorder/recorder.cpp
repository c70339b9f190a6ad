#include "recorder.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <system_error>

#include <spdlog/spdlog.h>

#include "dds/convert.hpp"
#include "dds/json.hpp"

namespace nanomrac::services {

namespace fs = std::filesystem;

namespace {

/// The run id every data message carries first (CDR: after the 4-byte encapsulation, an
/// 8-byte unsigned at offset 0 of the body), in the encapsulation's byte order.
std::uint64_t body_u64(const std::vector<std::uint8_t>& b, std::size_t at) {
  if (b.size() < 4 + at + 8) return 0;
  std::uint64_t v = 0;
  const bool little = b[1] == 1;
  for (std::size_t i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(b[4 + at + (little ? i : 7 - i)]) << (8 * i);
  return v;
}
std::uint64_t leading_run_id(const std::vector<std::uint8_t>& b) { return body_u64(b, 0); }
/// A SampleBlock's block_seq (the 8-byte unsigned after run_id).
std::uint64_t block_seq(const std::vector<std::uint8_t>& b) { return body_u64(b, 8); }

std::string hostname() {
  char buf[256] = {};
  if (gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

// The options checked, the directory made (the lab's: not for every local user) and
// writable: before any reader exists.
RecorderOptions prepared(RecorderOptions o) {
  validate(o);
  if (o.host.empty()) o.host = hostname();
  std::error_code ec;
  const bool existed = fs::exists(o.directory, ec);
  fs::create_directories(o.directory, ec);
  if (!existed && !ec)
    fs::permissions(o.directory, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec, ec);
  if (ec || !fs::is_directory(o.directory))
    throw std::runtime_error("recordings directory '" + o.directory + "': " +
                             (ec ? ec.message() : std::string("not a directory")));
  if (access(o.directory.c_str(), W_OK) != 0)
    throw std::runtime_error("recordings directory '" + o.directory + "' is not writable: " + std::strerror(errno));
  return o;
}

}  // namespace

// How long past the linger a run's file waits for sample blocks still being repaired.
constexpr std::chrono::seconds kBacklogWait{10};

// A file the policy keeps open: its storage and what the policy tracks of it.
struct Recorder::Sink {
  std::unique_ptr<RecordingFile> w;
  bool manual = false;
  std::uint64_t run_id = 0;
  std::string label;
  int part = 1;
  std::uint64_t counted = 0;  // of them, messages counted as written on this file (not context copies)
  std::chrono::steady_clock::time_point opened;
  std::optional<std::chrono::steady_clock::time_point> close_at;
  // A run's file waits past close_at for the sample blocks its summary says were
  // published (a reliable reader may still be repairing losses), up to give_up_at.
  // The count expected is from the first block this file saw (a recorder started during a
  // run never gets the earlier ones).
  std::uint64_t blocks = 0, blocks_expected = 0, first_block = UINT64_MAX;
  std::optional<std::chrono::steady_clock::time_point> give_up_at;
  bool run_annotated = false;
  bool failed = false;
};

void validate(const RecorderOptions& o) {
  if (o.directory.empty()) throw std::invalid_argument("--dir is empty: give the directory for the recordings");
  if (o.writer.chunk_size < 1024 || o.writer.chunk_size > (256u << 20))
    throw std::invalid_argument("--chunk-kib " + std::to_string(o.writer.chunk_size / 1024) +
                                " is out of range [1, 262144]");
  if (o.writer.flush_interval.count() < 10 || o.writer.flush_interval.count() > 60000)
    throw std::invalid_argument("--flush-ms " + std::to_string(o.writer.flush_interval.count()) +
                                " is out of range [10, 60000]");
  if (o.writer.zstd_level < 1 || o.writer.zstd_level > 19)
    throw std::invalid_argument("--zstd-level " + std::to_string(o.writer.zstd_level) + " is out of range [1, 19]");
  if (!(o.max_file_s >= 0.0) || !std::isfinite(o.max_file_s))
    throw std::invalid_argument("--max-file-s " + fmt_double(o.max_file_s) + " is out of range [0, inf) (0: never)");
  if (o.max_file_bytes != 0 && o.max_file_bytes < (1u << 20))
    throw std::invalid_argument("--max-file-mb " + std::to_string(o.max_file_bytes >> 20) +
                                " is out of range: 0 (never) or >= 1");
}

const char* to_string(RecorderOptions::TotalPolicy p) noexcept {
  return p == RecorderOptions::TotalPolicy::kStop ? "stop" : "delete-oldest";
}

RecorderOptions::TotalPolicy parse_total_policy(const std::string& s) {
  if (s == "stop") return RecorderOptions::TotalPolicy::kStop;
  if (s == "delete-oldest") return RecorderOptions::TotalPolicy::kDeleteOldest;
  throw std::invalid_argument("--total-policy '" + s + "' is not one of: stop, delete-oldest");
}

Recorder::Recorder(dds::Participant& part, RecorderOptions options)
    : ManagedNode("mrac-recorder", msg::STATE_INACTIVE, "waiting for a run", std::chrono::milliseconds(500)),
      opt_(prepared(std::move(options))),
      intake_(part, opt_.include_daq, opt_.queue_bytes) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(opt_.directory, ec))
    if (e.is_regular_file() && e.path().extension() == ".mcap") existing_bytes_ += e.file_size();
  ch_command_ = intake_.channel(dds::topics::kCommand);
  ch_run_ = intake_.channel(dds::topics::kRun);
  ch_summary_ = intake_.channel(dds::topics::kRunSummary);
  ch_notes_ = intake_.channel(dds::topics::kRunNotes);
  ch_samples_ = intake_.channel(dds::topics::kSamples);
  latest_state_.resize(intake_.topics().size() + 1);
  spdlog::info("mrac-recorder: recording into {} ({}, chunks of {} KiB flushed every {} ms{}{}), {} per run", opt_.directory,
               mcap::to_string(opt_.writer.compression), opt_.writer.chunk_size / 1024, opt_.writer.flush_interval.count(),
               opt_.writer.sync ? ", fdatasync" : "", opt_.include_daq ? ", DAQ topics included" : "",
               opt_.per_run ? "one file" : "no file");
  publish_status();
}

Recorder::~Recorder() {
  for (auto& s : sinks_)
    if (s->w) s->w->abandon();
}

void Recorder::spin_once(std::chrono::milliseconds max_wait) {
  std::deque<Item> batch;
  intake_.take(batch, max_wait);
  for (Item& it : batch) handle(it);
  const auto now = std::chrono::steady_clock::now();
  for (auto& s : sinks_)
    if (s->w && !s->failed) {
      try {
        s->w->flush_if_due(now);
      } catch (const std::exception& e) {
        fail(*s, e.what());
      }
    }
  finish_due_sinks();
  if (status_due()) publish_status();
}

void Recorder::handle(Item& it) {
  const RecordedTopic& t = intake_.topic(it.channel);
  std::uint64_t run_id = 0;
  if (t.kind == RecordKind::kData) {
    run_id = leading_run_id(it.bytes);
    if (opt_.per_run && run_id != 0 && run_id > last_closed_run_ && run_id != run_id_ && run_id > run_id_) {
      // The run's first data before its announcement: its file starts now.
      run_id_ = run_id;
      unopened_run_ = open(false, run_id, "", 1) ? 0 : run_id;
    }
  } else if (it.channel == ch_run_) {
    msg::RunInfo r;
    if (dds::decode(it.bytes.data(), it.bytes.size(), r)) {
      run_info_ = r;
      if (r.active() && opt_.per_run && r.run_id() != run_id_) {
        // A new run (or, for a recorder started during one, the run under way).
        for (auto& s : sinks_)
          if (!s->manual && !s->close_at) s->close_at = std::chrono::steady_clock::now() + opt_.linger;
        run_id_ = r.run_id();
        unopened_run_ = open(false, run_id_, "", 1) ? 0 : run_id_;
      }
      for (auto& s : sinks_)
        if (!s->manual && s->run_id == r.run_id()) {
          annotate_run(*s);
          if (!r.active() && !s->close_at) s->close_at = std::chrono::steady_clock::now() + opt_.end_timeout;
        }
    }
  }
  route(it, run_id);
  if (it.channel == ch_summary_) {
    msg::RunSummary sum;
    if (dds::decode(it.bytes.data(), it.bytes.size(), sum)) {
      last_summary_ = sum;
      if (sum.run_id() == unopened_run_) unopened_run_ = 0;  // what it missed ends with it
      for (auto& s : sinks_)
        if (!s->manual && s->run_id == sum.run_id()) {
          s->close_at = std::chrono::steady_clock::now() + opt_.linger;
          s->give_up_at = *s->close_at + kBacklogWait;
          s->blocks_expected = sum.blocks_published();
        }
    }
  } else if (it.channel == ch_notes_) {
    msg::RunNotes n;
    if (dds::decode(it.bytes.data(), it.bytes.size(), n) && n.run_id() != 0) {
      auto& kept = notes_[n.run_id()];
      if (n.revision() >= kept.revision()) kept = n;  // a late old revision never replaces a newer one
      while (notes_.size() > kNotesKept) notes_.erase(notes_.begin());
    }
  } else if (it.channel == ch_command_) {
    msg::Command c;
    if (dds::decode(it.bytes.data(), it.bytes.size(), c) &&
        (c.kind() == msg::CMD_RECORD_START || c.kind() == msg::CMD_RECORD_STOP)) {
      // (Recorded either way; answered only when its issuer is its writer's: dds/identity.hpp.)
      if (!it.participant.empty() && !dds::issuer_consistent(c, dds::Sender{it.participant, ""}))
        dds::note_refused(dds::topics::kCommand.name, dds::Sender{it.participant, ""}, "its issuer names another participant");
      else command(c, it.sender);
    }
  }
  // What a new file starts with.
  if (t.kind == RecordKind::kState || t.kind == RecordKind::kStatus) {
    latest_state_[it.channel] = std::move(it);
  } else if (t.kind == RecordKind::kControl) {
    control_ring_.push_back(std::move(it));
    while (control_ring_.size() > 256 ||
           (!control_ring_.empty() && control_ring_.front().log_ns + 60'000'000'000ull < control_ring_.back().log_ns))
      control_ring_.pop_front();
  }
}

void Recorder::route(const Item& it, std::uint64_t run_id) {
  ++handled_;
  bool wanted = false;
  Sink* wrote = nullptr;
  for (auto& s : sinks_) {
    if (!s->w) continue;
    if (run_id != 0 && !s->manual && s->run_id != run_id) continue;
    // A file stopped on an error stays listed until its run ends: what it would have
    // taken is lost.
    wanted = true;
    if (s->failed) continue;
    if (it.channel == ch_samples_) {  // counted first: a rotation in write() carries the count on
      ++s->blocks;
      s->first_block = std::min(s->first_block, block_seq(it.bytes));
    }
    Sink* target = s.get();
    if (write(*s, it) && !wrote) wrote = target;
  }
  // A run whose file could not be opened (a full disk) wanted its own messages and the
  // context ones while it runs.
  if (!wanted && unopened_run_ != 0 && (run_id == unopened_run_ || (run_id == 0 && run_id_ == unopened_run_)))
    wanted = true;
  if (!wanted) ++idle_;
  else if (!wrote) ++write_lost_;
  else {
    ++written_;
    // The sink may have been rolled (a new part) inside write(): attribute to what is there.
    for (auto& s : sinks_)
      if (s.get() == wrote) ++s->counted;
  }
}

bool Recorder::write(Sink& s, const Item& it) {
  try {
    s.w->write(it);
  } catch (const std::exception& e) {
    fail(s, e.what());
    return false;
  }
  if ((opt_.max_file_bytes && s.w->bytes_written() >= opt_.max_file_bytes) ||
      (opt_.max_file_s > 0 &&
       std::chrono::steady_clock::now() - s.opened >= std::chrono::duration<double>(opt_.max_file_s)))
    roll(s);
  else if (total_limit_reached())
    close(s, "the total size limit was reached");
  return true;
}

void Recorder::fail(Sink& s, const std::string& what) {
  s.failed = true;
  // The messages that were only in memory (the chunk being written) are lost too.
  // (Counted as written when handed to the file: they move to lost.)
  const std::uint64_t kept = s.w->abandon();
  const std::uint64_t gone = s.w->messages() > kept ? s.w->messages() - kept : 0;
  const std::uint64_t moved = std::min(gone, s.counted);
  written_ -= moved;
  write_lost_ += moved;
  s.counted -= moved;
  if (!s.close_at && s.manual) s.close_at = std::chrono::steady_clock::now();
  bytes_closed_ += s.w->bytes_written();
  error_ = what;
  const std::string why = "stopped " + s.w->path() + " on an I/O error (readable up to its last complete chunk): " + what;
  spdlog::error("mrac-recorder: {}", why);
  set_state(msg::STATE_FAULT, why);
}

bool Recorder::total_limit_reached() {
  if (opt_.max_total_bytes == 0) return false;
  std::uint64_t total = existing_bytes_ + bytes_closed_;
  for (auto& s : sinks_)
    if (s->w && !s->failed) total += s->w->bytes_written();
  if (total < opt_.max_total_bytes) return false;
  if (opt_.total_policy == RecorderOptions::TotalPolicy::kDeleteOldest) {
    // The oldest closed recordings go first; the open ones are never deleted.
    std::vector<fs::directory_entry> files;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(opt_.directory, ec))
      if (e.is_regular_file() && e.path().extension() == ".mcap") files.push_back(e);
    std::sort(files.begin(), files.end(),
              [](const auto& a, const auto& b) { return a.last_write_time() < b.last_write_time(); });
    for (const auto& f : files) {
      if (total < opt_.max_total_bytes) break;
      const bool open_now = std::any_of(sinks_.begin(), sinks_.end(), [&](const auto& s) {
        return s->w && fs::equivalent(s->w->path(), f.path(), ec);
      });
      if (open_now) continue;
      const std::uint64_t size = f.file_size(ec);
      if (fs::remove(f.path(), ec)) {
        spdlog::warn("mrac-recorder: total size limit {} bytes: deleted the oldest recording {} ({} bytes)",
                     opt_.max_total_bytes, f.path().string(), size);
        total -= std::min(total, size);
        const std::uint64_t from_existing = std::min(existing_bytes_, size);
        existing_bytes_ -= from_existing;
        bytes_closed_ -= std::min(bytes_closed_, size - from_existing);
      }
    }
    return total >= opt_.max_total_bytes;
  }
  if (state_ != msg::STATE_FAULT) {
    error_ = "total size limit " + std::to_string(opt_.max_total_bytes) + " bytes reached (" + std::to_string(total) +
             " bytes of .mcap files in " + opt_.directory + "): recording stopped";
    spdlog::error("mrac-recorder: {}", error_);
    set_state(msg::STATE_FAULT, error_);
  }
  return true;
}

Recorder::Sink* Recorder::open(bool manual, std::uint64_t run_id, const std::string& label, int part) {
  if (total_limit_reached()) {
    spdlog::error("mrac-recorder: no new recording ({}): {}", manual ? label : "run " + std::to_string(run_id), error_);
    return nullptr;
  }
  RecordingFile::Header h;
  h.host = opt_.host;
  h.domain = opt_.domain;
  h.manual = manual;
  h.label = label;
  h.run_id = run_id;
  h.part = part;
  h.started_ns = wall_ns();
  const std::string path = RecordingFile::new_path(opt_.directory, h);
  auto s = std::make_unique<Sink>();
  s->manual = manual;
  s->run_id = run_id;
  s->label = label;
  s->part = part;
  s->opened = std::chrono::steady_clock::now();
  // The context the file starts in: the newest state of each topic and the last commands.
  std::vector<const Item*> context;
  for (const auto& st : latest_state_)
    if (st) context.push_back(&*st);
  for (const auto& c : control_ring_) context.push_back(&c);
  try {
    s->w = std::make_unique<RecordingFile>(path, opt_.writer, intake_.topics(), h, context);
  } catch (const std::exception& e) {
    error_ = e.what();
    spdlog::error("mrac-recorder: cannot record {}: {}", path, error_);
    set_state(msg::STATE_FAULT, "cannot record " + path + ": " + error_);
    return nullptr;
  }
  spdlog::info("mrac-recorder: recording {} into {}", manual ? "'" + label + "'" : "run " + std::to_string(run_id), path);
  sinks_.push_back(std::move(s));
  Sink* p = sinks_.back().get();
  if (!manual) annotate_run(*p);
  error_.clear();
  set_state(msg::STATE_ACTIVE, "recording " + path);
  return p;
}

void Recorder::annotate_run(Sink& s) {
  if (s.run_annotated || !run_info_ || run_info_->run_id() != s.run_id || s.failed) return;
  try {
    s.w->write_run(*run_info_);
    s.run_annotated = true;
  } catch (const std::exception& e) {
    fail(s, e.what());
  }
}

void Recorder::close(Sink& s, const char* why) {
  if (!s.w || s.failed) return;
  try {
    if (!s.manual && last_summary_ && last_summary_->run_id() == s.run_id) s.w->write_summary(*last_summary_);
    if (!s.manual)
      if (const auto n = notes_.find(s.run_id); n != notes_.end()) s.w->write_notes(n->second);
    s.w->close();
  } catch (const std::exception& e) {
    fail(s, e.what());
    return;
  }
  bytes_closed_ += s.w->bytes_written();
  ++files_closed_;
  spdlog::info("mrac-recorder: closed {} ({}): {} messages, {} bytes", s.w->path(), why, s.w->messages(),
               s.w->bytes_written());
  if (!s.manual) last_closed_run_ = std::max(last_closed_run_, s.run_id);
}

void Recorder::roll(Sink& s) {
  const bool manual = s.manual;
  const std::uint64_t run = s.run_id;
  const std::string label = s.label;
  const int part = s.part + 1;
  const bool annotated = s.run_annotated;
  const auto close_at = s.close_at;  // a run that ended goes on ending in the next part
  const std::uint64_t closed_before = last_closed_run_;
  close(s, "rotation");
  last_closed_run_ = closed_before;  // the run goes on in the next part
  s.w.reset();
  const std::uint64_t blocks = s.blocks, expected = s.blocks_expected, first_block = s.first_block;
  const auto give_up_at = s.give_up_at;
  if (Sink* n = open(manual, run, label, part)) {
    n->close_at = close_at;
    n->blocks = blocks;  // counted over the run's parts
    n->blocks_expected = expected;
    n->first_block = first_block;
    n->give_up_at = give_up_at;
    if (annotated) annotate_run(*n);
  }
}

void Recorder::finish_due_sinks() {
  const auto now = std::chrono::steady_clock::now();
  for (auto& s : sinks_)
    if (s->w && !s->failed && s->close_at && now >= *s->close_at) {
      const std::uint64_t first = s->first_block == UINT64_MAX ? 0 : s->first_block;
      const std::uint64_t want = s->blocks_expected > first ? s->blocks_expected - first : 0;
      if (!s->manual && s->blocks < want && s->give_up_at && now < *s->give_up_at) continue;
      if (!s->manual && s->blocks < want)
        spdlog::warn("mrac-recorder: {}: {} of the run's {} sample blocks arrived within {} s of its summary; closing",
                     s->w->path(), s->blocks, want,
                     std::chrono::duration_cast<std::chrono::seconds>(opt_.linger + kBacklogWait).count());
      close(*s, s->manual ? "stopped" : "run over");
    }
  const std::size_t before = sinks_.size();
  sinks_.erase(std::remove_if(sinks_.begin(), sinks_.end(),
                              [&](const auto& s) {
                                if (s->failed) return s->close_at && now >= *s->close_at;
                                return !s->w || !s->w->is_open();
                              }),
               sinks_.end());
  if (sinks_.size() != before) {
    if (sinks_.empty() && state_ == msg::STATE_ACTIVE)
      set_state(msg::STATE_INACTIVE, "idle: " + std::to_string(files_closed_) + " file(s) recorded");
    else
      publish_status();
  }
}

void Recorder::command(const msg::Command& c, const std::string& sender) {
  const auto r = answer(
      c, sender, true, [this](const msg::Command& x) {
        msg::CommandReply rep;
        const std::string label = x.label().to_string();
        if (x.kind() == msg::CMD_RECORD_START) {
          for (auto& s : sinks_)
            if (s->manual && s->label == label && s->w && !s->failed) {
              rep.accepted(false);
              rep.reason("refused: already recording '" + label + "' into " + s->w->path());
              return rep;
            }
          Sink* s = open(true, 0, label, 1);
          rep.accepted(s != nullptr);
          rep.reason(s ? "recording into " + s->w->path() : "refused: " + error_);
        } else {
          std::string closed;
          for (auto& s : sinks_)
            if (s->manual && (label.empty() || s->label == label) && s->w && !s->failed) {
              close(*s, "stopped by command");
              closed += (closed.empty() ? "" : ", ") + s->w->path() + " (" + std::to_string(s->w->messages()) + " messages)";
            }
          finish_due_sinks();  // the reply's state says whether anything is still recording
          rep.accepted(!closed.empty());
          rep.reason(closed.empty() ? "refused: no manual recording" + (label.empty() ? "" : " '" + label + "'") +
                                          " in progress"
                                    : "closed " + closed);
        }
        spdlog::info("mrac-recorder: {} from {}: {}", dds::to_string(x.kind()), x.issuer().to_string(),
                     rep.reason().to_string());
        return rep;
      });
  if (r) intake_.publish_reply(dds::encode(*r));
  finish_due_sinks();
}

msg::RecorderStatus Recorder::status() const {
  msg::RecorderStatus st;
  st.state(state_);
  st.reason(reason_.substr(0, 255));
  st.directory(opt_.directory.substr(0, 255));
  std::uint64_t bytes = bytes_closed_;
  std::uint32_t open_files = 0;
  for (const auto& s : sinks_)
    if (s->w && !s->failed && s->w->is_open()) {
      ++open_files;
      st.file(s->w->path().substr(0, 255));
      if (!s->manual) st.run_id(s->run_id);
      bytes += s->w->bytes_written();
    }
  st.open_files(open_files);
  st.files_closed(files_closed_);
  // Received for a file: every message but those no file wanted (the recorder idle), and
  // those still queued; written + lost = received.
  const Intake::Counts in = intake_.counts();
  st.received(in.dropped + handled_ - idle_);
  st.lost(in.dropped + write_lost_);
  st.written(written_);
  st.bytes(bytes);
  st.error(error_.substr(0, 255));
  std::string sources;
  for (const auto& p : intake_.sources()) {
    if (sources.size() + p.size() + 1 > 511) break;
    sources += (sources.empty() ? "" : " ") + p;
  }
  st.sources(sources);
  return st;
}

void Recorder::publish_status() {
  intake_.publish_status(dds::encode(status()));
  status_sent();
}

void Recorder::shutdown() {
  spin_once(std::chrono::milliseconds(0));
  for (auto& s : sinks_) close(*s, "shutdown");
  finish_due_sinks();
  set_state(msg::STATE_FINALIZED, "shut down");
  // The goodbye is what tells the gateway this recorder stopped rather than died: give it up to
  // a second to be acknowledged before the participant (and its unsent samples) goes.
  intake_.wait_status_acknowledged(std::chrono::seconds(1));
  spdlog::info("mrac-recorder: stopped; {} file(s), {} messages written, {} lost", files_closed_, written_,
               status().lost());
}

}  // namespace nanomrac::services
