#include "recording_file.hpp"

#include <cctype>
#include <ctime>
#include <filesystem>
#include <map>

#include "config/service_config.hpp"
#include "dds/convert.hpp"
#include "idl/idl_text.hpp"

namespace nanomrac::services {

namespace fs = std::filesystem;

namespace {

std::string safe_label(const std::string& s) {
  std::string out;
  for (char c : s) out += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  return out.empty() ? "manual" : out.substr(0, 48);
}

}  // namespace

std::string RecordingFile::new_path(const std::string& directory, const Header& h) {
  const std::uint64_t now = h.started_ns;
  char run[32];
  std::snprintf(run, sizeof run, "run-%06llu", static_cast<unsigned long long>(h.run_id));
  std::string name = (h.manual ? safe_label(h.label) : std::string(run)) + "-" + utc_stamp(now, true);
  if (h.part > 1) {
    char p[16];
    std::snprintf(p, sizeof p, "-part%02d", h.part);
    name += p;
  }
  std::string path = (fs::path(directory) / (name + ".mcap")).string();
  for (int i = 2; fs::exists(path); ++i)
    path = (fs::path(directory) / (name + "-" + std::to_string(i) + ".mcap")).string();
  return path;
}

std::string utc_stamp(std::uint64_t ns, bool compact) {
  const std::time_t t = static_cast<std::time_t>(ns / 1000000000ull);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, compact ? "%Y%m%dT%H%M%SZ" : "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::uint64_t wall_ns() {
  return static_cast<std::uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
}

std::string fmt_double(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

RecordingFile::RecordingFile(std::string path, const mcap::WriterOptions& options,
                             const std::vector<RecordedTopic>& topics, const Header& h,
                             const std::vector<const RecordedItem*>& context)
    : path_(std::move(path)) {
  try {
    mcap::WriterOptions wo = options;
    wo.profile = "";  // the DDS/IDL profile is not one of MCAP's well-known profiles
    w_ = std::make_unique<mcap::Writer>(path_, wo);
    std::map<std::uint16_t, bool> schemas;
    for (const auto& t : topics)
      if (schemas.emplace(t.schema, true).second) w_->add_schema({t.schema, t.type, "omgidl", std::string(msg::idl_text())});
    for (const auto& t : topics) {
      if (!t.read) continue;
      w_->add_channel({t.channel, t.schema, t.topic->name, "cdr", {{"qos_profile", t.reader_profile}, {"type", t.type}}});
    }
    w_->write_metadata({"recording",
                        {{"software", std::string("nanomrac ") + NANOMRAC_VERSION},
                         {"recorder", "mrac-recorder"},
                         {"host", h.host},
                         {"domain", std::to_string(h.domain)},
                         {"started_utc", utc_stamp(h.started_ns, false)},
                         {"mode", h.manual ? "manual" : "run"},
                         {"label", h.label},
                         {"run_id", std::to_string(h.run_id)},
                         {"part", std::to_string(h.part)},
                         {"compression", mcap::to_string(options.compression)}}});
    // The context the file starts in, with the messages' own times.
    for (const RecordedItem* c : context) write(*c);
    w_->flush();
  } catch (...) {
    if (w_) w_->abandon();
    throw;
  }
}

void RecordingFile::write(const RecordedItem& it) {
  w_->write(mcap::MessageView{it.channel, it.sequence, it.log_ns, it.publish_ns, it.bytes.data(), it.bytes.size()});
  ++messages_;
}

void RecordingFile::write_run(const msg::RunInfo& r) {
  const msg::RunSpec& sp = r.spec();
  mcap::Metadata run{"run",
                     {{"run_id", std::to_string(r.run_id())},
                      {"clock", dds::to_string(r.clock())},
                      {"config_id", std::to_string(r.config().config_id())}}};
  try {
    for (auto& [key, text] : config::run_texts(dds::from_msg(sp))) run.entries.emplace("spec." + key, text);
  } catch (const std::exception& e) {
    run.entries.emplace("spec", std::string("(not convertible: ") + e.what() + ")");
  }
  w_->write_metadata(run);
  std::string yaml;
  try {
    yaml = config::to_yaml(dds::from_msg(r.config()), dds::from_msg(sp));
  } catch (const std::exception& e) {
    yaml = std::string("# the run's configuration could not be converted: ") + e.what() + "\n";
  }
  const std::uint64_t now = wall_ns();
  w_->write_attachment({now, now, "configuration.yaml", "application/yaml", yaml});
}

void RecordingFile::write_summary(const msg::RunSummary& m) {
  w_->write_metadata({"summary",
                      {{"run_id", std::to_string(m.run_id())},
                       {"end", dds::to_string(m.end())},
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

void RecordingFile::write_notes(const msg::RunNotes& n) {
  w_->write_metadata({"notes",
                      {{"run_id", std::to_string(n.run_id())},
                       {"revision", std::to_string(n.revision())},
                       {"preset", n.preset().to_string()},
                       {"preset_version", std::to_string(n.preset_version())},
                       {"sample", n.sample().to_string()},
                       {"operator", n.operator_name().to_string()},
                       {"notes", n.notes().to_string()},
                       {"tags", n.tags().to_string()},
                       {"edited_by", n.edited_by().to_string()},
                       {"edited_utc", utc_stamp(n.edited_unix_ns(), false)}}});
}

std::uint64_t RecordingFile::abandon() {
  w_->abandon();
  try {
    return mcap::Reader(path_).scan().statistics.message_count;
  } catch (const std::exception&) {
    return 0;
  }
}

}  // namespace nanomrac::services
