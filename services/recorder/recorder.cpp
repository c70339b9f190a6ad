#include "recorder.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <cctype>
#include <map>
#include <system_error>
#include <thread>

#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <spdlog/spdlog.h>

#include "config/service_config.hpp"
#include "dds/convert.hpp"
#include "dds/json.hpp"
#include "idl/idl_text.hpp"

namespace nanomrac::services {

namespace fdds = eprosima::fastdds::dds;
namespace fs = std::filesystem;

namespace {

enum class Kind { kData, kState, kControl, kStatus };

struct TopicDef {
  const dds::topics::Topic* topic;
  const char* reader_profile;  // the recorder's reader: the QoS the topic needs
  Kind kind;
  bool daq;
};

// The registry's kinds as the recorder files them: the DAQ's own link is per-sample data,
// recorded only with --include-daq.
constexpr TopicDef def_of(const dds::topics::Topic& t) {
  using K = dds::topics::Kind;
  const Kind k = t.kind == K::kState    ? Kind::kState
                 : t.kind == K::kStatus  ? Kind::kStatus
                 : t.kind == K::kControl ? Kind::kControl
                                         : Kind::kData;
  return {&t, t.recorder_profile, k, t.kind == K::kDaq};
}

// Every nanomrac topic, in the registry's order (common/dds/topics.def, which names the
// recorder's reader profile of each). Reliable topics are read reliably with the writers' own
// history kinds (KEEP_ALL data and commands); state topics with a deeper history than their
// writers' (a burst of states is not collapsed while the recorder is busy); best-effort
// telemetry best effort.
const TopicDef kTopics[] = {
#define NANOMRAC_IDENTITY(...)
#define NANOMRAC_TOPIC(id, ...) def_of(dds::topics::id),
#include "dds/topics.def"
#undef NANOMRAC_TOPIC
#undef NANOMRAC_IDENTITY
};

std::uint64_t to_ns(const eprosima::fastrtps::rtps::Time_t& t) {
  return static_cast<std::uint64_t>(t.seconds()) * 1000000000ull + t.nanosec();
}

std::uint64_t wall_ns() {
  return static_cast<std::uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
}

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

std::string utc_stamp(std::uint64_t ns, bool compact) {
  const std::time_t t = static_cast<std::time_t>(ns / 1000000000ull);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, compact ? "%Y%m%dT%H%M%SZ" : "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string hostname() {
  char buf[256] = {};
  if (gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

std::string safe_label(const std::string& s) {
  std::string out;
  for (char c : s) out += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  return out.empty() ? "manual" : out.substr(0, 48);
}

std::string fmt_double(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

}  // namespace

struct Recorder::Topic {
  class Listener : public fdds::DataReaderListener {
   public:
    Listener(Recorder& r, std::uint16_t ch, const dds::topics::Topic& t)
        : r_(r), ch_(ch), topic_(t), secured_(r.part_.secured()) {}
    void on_data_available(fdds::DataReader* reader) override {
      RawSample s;
      fdds::SampleInfo info;
      while (reader->take_next_sample(&s, &info) == ReturnCode_t::RETCODE_OK) {
        if (!info.valid_data) continue;
        // Only what the topic's publishers wrote is recorded (dds/identity.hpp).
        const dds::Sender who = dds::sender_of(info);
        if (secured_ && !dds::listed(topic_.publishers, who.identity)) {
          dds::note_refused(topic_.name, who, "not a publisher of this topic");
          continue;
        }
        const bool command = &topic_ == &dds::topics::kCommand;
        r_.on_sample(ch_, std::move(s), to_ns(info.reception_timestamp), to_ns(info.source_timestamp),
                     command ? who.key() : std::string(), command && secured_ ? who.participant : std::string());
        s.bytes.clear();
      }
    }
    void on_subscription_matched(fdds::DataReader* reader, const fdds::SubscriptionMatchedStatus& st) override {
      r_.sources_.on_subscription_matched(reader, st);
    }

   private:
    Recorder& r_;
    std::uint16_t ch_;
    const dds::topics::Topic& topic_;
    bool secured_;
  };

  TopicDef def;
  std::string type;
  std::uint16_t channel = 0;  // MCAP channel id (index + 1)
  std::uint16_t schema = 0;
  std::unique_ptr<Listener> listener;
  fdds::Topic* topic = nullptr;
  fdds::DataReader* reader = nullptr;
};

// How long past the linger a run's file waits for sample blocks still being repaired.
constexpr std::chrono::seconds kBacklogWait{10};

struct Recorder::Sink {
  std::unique_ptr<mcap::Writer> w;
  std::string path;
  bool manual = false;
  std::uint64_t run_id = 0;
  std::string label;
  int part = 1;
  std::uint64_t messages = 0;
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

Recorder::Recorder(dds::Participant& part, RecorderOptions options) : part_(part), opt_(std::move(options)) {
  validate(opt_);
  if (opt_.host.empty()) opt_.host = hostname();
  std::error_code ec;
  const bool existed = fs::exists(opt_.directory, ec);
  fs::create_directories(opt_.directory, ec);
  // A directory made here is the lab's: not for every local user (the files are 0640).
  if (!existed && !ec)
    fs::permissions(opt_.directory, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec, ec);
  if (ec || !fs::is_directory(opt_.directory))
    throw std::runtime_error("recordings directory '" + opt_.directory + "': " +
                             (ec ? ec.message() : std::string("not a directory")));
  if (access(opt_.directory.c_str(), W_OK) != 0)
    throw std::runtime_error("recordings directory '" + opt_.directory + "' is not writable: " + std::strerror(errno));
  for (const auto& e : fs::directory_iterator(opt_.directory, ec))
    if (e.is_regular_file() && e.path().extension() == ".mcap") existing_bytes_ += e.file_size();

  std::map<std::string, std::uint16_t> schema_ids;
  std::uint16_t index = 0;
  for (const TopicDef& d : kTopics) {
    ++index;
    auto t = std::make_unique<Topic>();
    t->def = d;
    t->type = dds::type_of_topic(d.topic->name);
    t->channel = index;
    auto [it, inserted] = schema_ids.emplace(t->type, static_cast<std::uint16_t>(schema_ids.size() + 1));
    t->schema = it->second;
    if (d.topic == &dds::topics::kCommand) ch_command_ = index;
    if (d.topic == &dds::topics::kCommandReply) ch_reply_ = index;
    if (d.topic == &dds::topics::kRun) ch_run_ = index;
    if (d.topic == &dds::topics::kRunSummary) ch_summary_ = index;
    if (d.topic == &dds::topics::kSamples) ch_samples_ = index;
    if (d.topic == &dds::topics::kRecorderStatus) ch_status_ = index;
    topics_.push_back(std::move(t));
  }
  sequence_.assign(topics_.size() + 1, 0);
  latest_state_.resize(topics_.size() + 1);
  // Readers last: a listener may fire at once.
  for (auto& t : topics_) {
    if (t->def.daq && !opt_.include_daq) continue;
    t->topic = part_.topic(t->def.topic->name, fdds::TypeSupport(new RawType(t->type, dds::max_wire_size(t->type))));
    t->listener = std::make_unique<Topic::Listener>(*this, t->channel, *t->def.topic);
    t->reader = part_.subscriber()->create_datareader_with_profile(
        t->topic, t->def.reader_profile, t->listener.get(),
        fdds::StatusMask::data_available() << fdds::StatusMask::subscription_matched());
    if (!t->reader)
      throw std::runtime_error(std::string("DDS: cannot create the recorder's reader on '") + t->def.topic->name +
                               "' with QoS profile '" + t->def.reader_profile + "'");
  }
  auto writer = [&](std::uint16_t ch, const char* profile) {
    fdds::DataWriter* w = part_.publisher()->create_datawriter_with_profile(topics_[ch - 1]->topic, profile);
    if (!w) throw std::runtime_error(std::string("DDS: cannot create the recorder's writer on '") +
                                     topics_[ch - 1]->def.topic->name + "'");
    return w;
  };
  reply_writer_ = writer(ch_reply_, dds::topics::kCommandReply.writer_profile);
  status_writer_ = writer(ch_status_, dds::topics::kRecorderStatus.writer_profile);
  spdlog::info("mrac-recorder: recording into {} ({}, chunks of {} KiB flushed every {} ms{}{}), {} per run", opt_.directory,
               mcap::to_string(opt_.writer.compression), opt_.writer.chunk_size / 1024, opt_.writer.flush_interval.count(),
               opt_.writer.sync ? ", fdatasync" : "", opt_.include_daq ? ", DAQ topics included" : "",
               opt_.per_run ? "one file" : "no file");
  publish_status();
}

Recorder::~Recorder() {
  for (auto& t : topics_)
    if (t->reader) {
      t->reader->set_listener(nullptr);
      part_.subscriber()->delete_datareader(t->reader);
    }
  if (reply_writer_) part_.publisher()->delete_datawriter(reply_writer_);
  if (status_writer_) part_.publisher()->delete_datawriter(status_writer_);
  for (auto& s : sinks_)
    if (s->w) s->w->abandon();
}

void Recorder::on_sample(std::uint16_t channel, RawSample&& s, std::uint64_t log_ns, std::uint64_t pub_ns,
                         std::string sender, std::string participant) {
  std::lock_guard lock(mu_);
  ++received_;
  const std::uint32_t seq = ++sequence_[channel];
  if (queued_bytes_ + s.bytes.size() > opt_.queue_bytes) {
    ++dropped_;  // never silent: in the status (lost) and visible as a gap in the sequence
    return;
  }
  queued_bytes_ += s.bytes.size();
  queue_.push_back(Item{channel, seq, log_ns, pub_ns, std::move(s.bytes), std::move(sender), std::move(participant)});
}

void Recorder::spin_once(std::chrono::milliseconds max_wait) {
  std::deque<Item> batch;
  const auto until = std::chrono::steady_clock::now() + max_wait;
  for (;;) {
    {
      std::lock_guard lock(mu_);
      batch.swap(queue_);
      queued_bytes_ = 0;
    }
    if (!batch.empty() || std::chrono::steady_clock::now() >= until) break;
    // Polled, not signalled: a wake-up per message would cost more than the latency
    // (the file is flushed every flush interval anyway).
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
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
  if (now >= next_status_) publish_status();
}

void Recorder::handle(Item& it) {
  const Topic& t = *topics_[it.channel - 1];
  std::uint64_t run_id = 0;
  if (t.def.kind == Kind::kData) {
    run_id = leading_run_id(it.bytes);
    if (opt_.per_run && run_id != 0 && run_id > last_closed_run_ && run_id != current_run_ && run_id > current_run_) {
      // The run's first data before its announcement: its file starts now.
      current_run_ = run_id;
      unopened_run_ = open(false, run_id, "", 1) ? 0 : run_id;
    }
  } else if (it.channel == ch_run_) {
    msg::RunInfo r;
    if (dds::decode(it.bytes.data(), it.bytes.size(), r)) {
      run_info_ = r;
      if (r.active() && opt_.per_run && r.run_id() != current_run_) {
        // A new run (or, for a recorder started during one, the run under way).
        for (auto& s : sinks_)
          if (!s->manual && !s->close_at) s->close_at = std::chrono::steady_clock::now() + opt_.linger;
        current_run_ = r.run_id();
        unopened_run_ = open(false, current_run_, "", 1) ? 0 : current_run_;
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
  if (t.def.kind == Kind::kState || t.def.kind == Kind::kStatus) {
    latest_state_[it.channel] = std::move(it);
  } else if (t.def.kind == Kind::kControl) {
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
  if (!wanted && unopened_run_ != 0 && (run_id == unopened_run_ || (run_id == 0 && current_run_ == unopened_run_)))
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
    s.w->write(mcap::MessageView{it.channel, it.sequence, it.log_ns, it.publish_ns, it.bytes.data(), it.bytes.size()});
    ++s.messages;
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
  s.w->abandon();
  // The messages that were only in memory (the chunk being written) are lost too.
  // (Counted as written when handed to the file: they move to lost.)
  std::uint64_t gone = s.messages;
  try {
    const std::uint64_t kept = mcap::Reader(s.path).scan().statistics.message_count;
    gone = s.messages > kept ? s.messages - kept : 0;
  } catch (const std::exception&) {
  }
  const std::uint64_t moved = std::min(gone, s.counted);
  written_ -= moved;
  write_lost_ += moved;
  s.counted -= moved;
  if (!s.close_at && s.manual) s.close_at = std::chrono::steady_clock::now();
  error_ = what;
  state_ = msg::STATE_FAULT;
  reason_ = "stopped " + s.path + " on an I/O error (readable up to its last complete chunk): " + what;
  spdlog::error("mrac-recorder: {}", reason_);
  bytes_closed_ += s.w->bytes_written();
  publish_status();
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
        return s->w && fs::equivalent(s->path, f.path(), ec);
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
    state_ = msg::STATE_FAULT;
    error_ = "total size limit " + std::to_string(opt_.max_total_bytes) + " bytes reached (" + std::to_string(total) +
             " bytes of .mcap files in " + opt_.directory + "): recording stopped";
    reason_ = error_;
    spdlog::error("mrac-recorder: {}", error_);
  }
  return true;
}

Recorder::Sink* Recorder::open(bool manual, std::uint64_t run_id, const std::string& label, int part) {
  if (total_limit_reached()) {
    spdlog::error("mrac-recorder: no new recording ({}): {}", manual ? label : "run " + std::to_string(run_id), error_);
    return nullptr;
  }
  const std::uint64_t now = wall_ns();
  char run[32];
  std::snprintf(run, sizeof run, "run-%06llu", static_cast<unsigned long long>(run_id));
  std::string name = (manual ? safe_label(label) : std::string(run)) + "-" + utc_stamp(now, true);
  if (part > 1) {
    char p[16];
    std::snprintf(p, sizeof p, "-part%02d", part);
    name += p;
  }
  std::string path = (fs::path(opt_.directory) / (name + ".mcap")).string();
  for (int i = 2; fs::exists(path); ++i) path = (fs::path(opt_.directory) / (name + "-" + std::to_string(i) + ".mcap")).string();
  auto s = std::make_unique<Sink>();
  s->path = path;
  s->manual = manual;
  s->run_id = run_id;
  s->label = label;
  s->part = part;
  s->opened = std::chrono::steady_clock::now();
  try {
    mcap::WriterOptions wo = opt_.writer;
    wo.profile = "";  // the DDS/IDL profile is not one of MCAP's well-known profiles
    s->w = std::make_unique<mcap::Writer>(path, wo);
    std::map<std::uint16_t, bool> schemas;
    for (const auto& t : topics_) {
      if (schemas.emplace(t->schema, true).second)
        s->w->add_schema({t->schema, t->type, "omgidl", std::string(msg::idl_text())});
    }
    for (const auto& t : topics_) {
      if (t->def.daq && !opt_.include_daq) continue;
      s->w->add_channel({t->channel, t->schema, t->def.topic->name, "cdr",
                         {{"qos_profile", t->def.reader_profile}, {"type", t->type}}});
    }
    s->w->write_metadata({"recording",
                          {{"software", std::string("nanomrac ") + NANOMRAC_VERSION},
                           {"recorder", "mrac-recorder"},
                           {"host", opt_.host},
                           {"domain", std::to_string(opt_.domain)},
                           {"started_utc", utc_stamp(now, false)},
                           {"mode", manual ? "manual" : "run"},
                           {"label", label},
                           {"run_id", std::to_string(run_id)},
                           {"part", std::to_string(part)},
                           {"compression", mcap::to_string(opt_.writer.compression)}}});
    // The context the file starts in: the newest state of each topic and the last
    // commands (with their own times).
    for (const auto& st : latest_state_)
      if (st) {
        s->w->write({st->channel, st->sequence, st->log_ns, st->publish_ns, st->bytes.data(), st->bytes.size()});
        ++s->messages;
      }
    for (const auto& c : control_ring_) {
      s->w->write({c.channel, c.sequence, c.log_ns, c.publish_ns, c.bytes.data(), c.bytes.size()});
      ++s->messages;
    }
    s->w->flush();
  } catch (const std::exception& e) {
    error_ = e.what();
    state_ = msg::STATE_FAULT;
    reason_ = "cannot record " + path + ": " + error_;
    spdlog::error("mrac-recorder: {}", reason_);
    if (s->w) s->w->abandon();
    publish_status();
    return nullptr;
  }
  spdlog::info("mrac-recorder: recording {} into {}", manual ? "'" + label + "'" : "run " + std::to_string(run_id), path);
  sinks_.push_back(std::move(s));
  Sink* p = sinks_.back().get();
  if (!manual) annotate_run(*p);
  state_ = msg::STATE_ACTIVE;
  error_.clear();
  reason_ = "recording " + path;
  publish_status();
  return p;
}

void Recorder::annotate_run(Sink& s) {
  if (s.run_annotated || !run_info_ || run_info_->run_id() != s.run_id || s.failed) return;
  const msg::RunInfo& r = *run_info_;
  const msg::RunSpec& sp = r.spec();
  try {
    s.w->write_metadata({"run",
                         {{"run_id", std::to_string(r.run_id())},
                          {"clock", r.clock().to_string()},
                          {"config_id", std::to_string(r.config().config_id())},
                          {"spec.name", sp.name().to_string()},
                          {"spec.reference", sp.reference().to_string()},
                          {"spec.amplitude_um", fmt_double(sp.amplitude_um())},
                          {"spec.fr_hz", fmt_double(sp.fr_hz())},
                          {"spec.duration_s", fmt_double(sp.duration_s())},
                          {"spec.payload_at_start", sp.payload_at_start() ? "true" : "false"},
                          {"spec.change_time_s", fmt_double(sp.change_time_s())},
                          {"spec.adapt", sp.adapt() ? "true" : "false"},
                          {"spec.initial_estimate_scale", fmt_double(sp.initial_estimate_scale())}}});
    std::string yaml;
    try {
      yaml = config::to_yaml(dds::from_msg(r.config()), dds::from_msg(sp));
    } catch (const std::exception& e) {
      yaml = std::string("# the run's configuration could not be converted: ") + e.what() + "\n";
    }
    const std::uint64_t now = wall_ns();
    s.w->write_attachment({now, now, "configuration.yaml", "application/yaml", yaml});
    s.run_annotated = true;
  } catch (const std::exception& e) {
    fail(s, e.what());
  }
}

void Recorder::close(Sink& s, const char* why) {
  if (!s.w || s.failed) return;
  try {
    if (!s.manual && last_summary_ && last_summary_->run_id() == s.run_id) {
      const msg::RunSummary& m = *last_summary_;
      s.w->write_metadata({"summary",
                           {{"run_id", std::to_string(m.run_id())},
                            {"end", m.end().to_string()},
                            {"reason", m.reason().to_string()},
                            {"samples", std::to_string(m.samples())},
                            {"window", m.window().to_string()},
                            {"rmse_um", fmt_double(m.rmse_um())},
                            {"rmse_rel", fmt_double(m.rmse_rel())},
                            {"max_err_um", fmt_double(m.max_err_um())},
                            {"blocks_published", std::to_string(m.blocks_published())},
                            {"theta_sequence", std::to_string(m.theta_sequence())},
                            {"ring_drops", std::to_string(m.ring_drops())}}});
    }
    s.w->close();
  } catch (const std::exception& e) {
    fail(s, e.what());
    return;
  }
  bytes_closed_ += s.w->bytes_written();
  ++files_closed_;
  spdlog::info("mrac-recorder: closed {} ({}): {} messages, {} bytes", s.path, why, s.messages, s.w->bytes_written());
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
                     s->path, s->blocks, want,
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
    if (sinks_.empty() && state_ == msg::STATE_ACTIVE) {
      state_ = msg::STATE_INACTIVE;
      reason_ = "idle: " + std::to_string(files_closed_) + " file(s) recorded";
    }
    publish_status();
  }
}

void Recorder::command(const msg::Command& c, const std::string& sender) {
  const auto r = requests_.answer(
      c, sender, true, "mrac-recorder",
      [this](const msg::Command& x) {
        msg::CommandReply rep;
        const std::string label = x.label().to_string();
        if (x.kind() == msg::CMD_RECORD_START) {
          for (auto& s : sinks_)
            if (s->manual && s->label == label && s->w && !s->failed) {
              rep.accepted(false);
              rep.reason("refused: already recording '" + label + "' into " + s->path);
              return rep;
            }
          Sink* s = open(true, 0, label, 1);
          rep.accepted(s != nullptr);
          rep.reason(s ? "recording into " + s->path : "refused: " + error_);
        } else {
          std::string closed;
          for (auto& s : sinks_)
            if (s->manual && (label.empty() || s->label == label) && s->w && !s->failed) {
              close(*s, "stopped by command");
              closed += (closed.empty() ? "" : ", ") + s->path + " (" + std::to_string(s->messages) + " messages)";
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
      },
      [this](msg::CommandReply& x) {
        x.state(state_);
        x.run_id(current_run_);
      });
  if (r) write_raw(ch_reply_, dds::encode(*r));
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
      st.file(s->path.substr(0, 255));
      if (!s->manual) st.run_id(s->run_id);
      bytes += s->w->bytes_written();
    }
  st.open_files(open_files);
  st.files_closed(files_closed_);
  {
    // Received for a file: every message but those no file wanted (the recorder idle), and
    // those still queued; written + lost = received.
    std::lock_guard lock(mu_);
    st.received(dropped_ + handled_ - idle_);
    st.lost(dropped_ + write_lost_);
  }
  st.written(written_);
  st.bytes(bytes);
  st.error(error_.substr(0, 255));
  std::string sources;
  for (const auto& p : sources_.participants()) {
    if (sources.size() + p.size() + 1 > 511) break;
    sources += (sources.empty() ? "" : " ") + p;
  }
  st.sources(sources);
  return st;
}

void Recorder::publish_status() {
  write_raw(ch_status_, dds::encode(status()));
  next_status_ = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
}

void Recorder::write_raw(std::uint16_t channel, const std::vector<std::uint8_t>& bytes) {
  RawSample s{bytes};
  fdds::DataWriter* w = channel == ch_reply_ ? reply_writer_ : status_writer_;
  if (w && !w->write(&s)) spdlog::warn("mrac-recorder: DDS refused a {} message", topics_[channel - 1]->def.topic->name);
}

void Recorder::shutdown() {
  spin_once(std::chrono::milliseconds(0));
  for (auto& s : sinks_) close(*s, "shutdown");
  finish_due_sinks();
  state_ = msg::STATE_FINALIZED;
  reason_ = "shut down";
  publish_status();
  // The goodbye is what tells the gateway this recorder stopped rather than died: give it up to
  // a second to be acknowledged before the participant (and its unsent samples) goes.
  if (status_writer_) status_writer_->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(1, 0));
  spdlog::info("mrac-recorder: stopped; {} file(s), {} messages written, {} lost", files_closed_, written_,
               status().lost());
}

}  // namespace nanomrac::services
