#include "record_command.hpp"
#include "scan_command.hpp"
#include "sim/scan.hpp"

#include <cmath>
#include <algorithm>
#include <ctime>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "config/service_config.hpp"
#include "design_config.hpp"
#include "dds/convert.hpp"
#include "dds/json.hpp"
#include "estimation/replay.hpp"
#include "estimation/run_estimator.hpp"
#include "figures.hpp"
#include "gnuplot.hpp"
#include "loop/tracking.hpp"
#include "mcap/mcap.hpp"
#include "recording.hpp"
#include "sim/experiment.hpp"

namespace nanomrac::cli {

namespace {
using nlohmann::json;

std::string utc(std::uint64_t ns) {
  const std::time_t t = static_cast<std::time_t>(ns / 1000000000ull);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[40];
  std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M:%S", &tm);
  char ms[8];
  std::snprintf(ms, sizeof ms, ".%03u", static_cast<unsigned>((ns / 1000000ull) % 1000));
  return std::string(buf) + ms + " UTC";
}

std::string bytes_text(std::uint64_t b) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(1);
  if (b >= (1ull << 20)) s << static_cast<double>(b) / 1048576.0 << " MiB";
  else if (b >= 1024) s << static_cast<double>(b) / 1024.0 << " KiB";
  else s << b << " B";
  return s.str();
}

// When the recorder opened the file (its "recording" metadata's started_utc, to the second;
// 0: not a recorder's file). A file starts with context — the newest state of each topic
// and the last commands, with their own older times — so the recording's own span starts
// here, not at its oldest message.
std::uint64_t recording_started_ns(const mcap::Scan& s) {
  for (const auto& m : s.metadata) {
    if (m.name != "recording") continue;
    const auto it = m.entries.find("started_utc");
    if (it == m.entries.end()) return 0;
    std::tm tm{};
    if (!strptime(it->second.c_str(), "%Y-%m-%dT%H:%M:%SZ", &tm)) return 0;
    return static_cast<std::uint64_t>(timegm(&tm)) * 1000000000ull;
  }
  return 0;
}

json scan_json(const std::string& path, const mcap::Scan& s) {
  json j;
  j["file"] = path;
  j["library"] = s.header.library;
  j["profile"] = s.header.profile;
  j["complete"] = s.has_summary;
  j["file_size"] = s.file_size;
  j["valid_end"] = s.valid_end;
  j["messages"] = s.statistics.message_count;
  // The span recorded (from the file's start, the context before it excluded) and, apart,
  // where the oldest message (context) lies.
  const std::uint64_t opened = recording_started_ns(s);
  const std::uint64_t start = std::max(s.statistics.message_start_time, std::min(opened, s.statistics.message_end_time));
  j["start_ns"] = start;
  j["end_ns"] = s.statistics.message_end_time;
  j["oldest_ns"] = s.statistics.message_start_time;
  j["duration_s"] = s.statistics.message_count ? 1e-9 * static_cast<double>(s.statistics.message_end_time - start) : 0.0;
  std::uint64_t comp = 0, unc = 0;
  std::map<std::string, std::uint64_t> by;
  for (const auto& c : s.chunks) {
    comp += c.compressed_size;
    unc += c.uncompressed_size;
    ++by[c.compression.empty() ? "none" : c.compression];
  }
  j["chunks"] = {{"count", s.chunks.size()}, {"compressed_bytes", comp}, {"uncompressed_bytes", unc},
                 {"ratio", comp ? static_cast<double>(unc) / static_cast<double>(comp) : 0.0}, {"compression", by}};
  json ch = json::array();
  for (const auto& [id, c] : s.channels) {
    const auto it = s.statistics.channel_message_counts.find(id);
    const auto sc = s.schemas.find(c.schema_id);
    ch.push_back({{"id", id}, {"topic", c.topic}, {"messages", it == s.statistics.channel_message_counts.end() ? 0 : it->second},
                  {"schema", sc == s.schemas.end() ? "" : sc->second.name},
                  {"schema_encoding", sc == s.schemas.end() ? "" : sc->second.encoding},
                  {"message_encoding", c.message_encoding}, {"metadata", c.metadata}});
  }
  j["channels"] = ch;
  json md = json::array();
  for (const auto& m : s.metadata) md.push_back({{"name", m.name}, {"entries", m.entries}});
  j["metadata"] = md;
  json at = json::array();
  for (const auto& a : s.attachments)
    at.push_back({{"name", a.name}, {"media_type", a.media_type}, {"bytes", a.data.size()}});
  j["attachments"] = at;
  j["problems"] = s.problems;
  return j;
}

void print_info(std::ostream& out, const json& j) {
  out << "file:        " << j["file"].get<std::string>() << " (" << bytes_text(j["file_size"]) << ")\n";
  out << "library:     " << j["library"].get<std::string>() << "\n";
  if (j["complete"].get<bool>()) {
    out << "summary:     yes (closed cleanly)\n";
  } else {
    out << "summary:     none — the file was not closed (recorder killed, disk full?); readable up to byte "
        << j["valid_end"].get<std::uint64_t>() << " (its last complete record); `mrac record recover` adds one\n";
  }
  out << "messages:    " << j["messages"].get<std::uint64_t>() << "\n";
  const auto& c = j["chunks"];
  out << "chunks:      " << c["count"].get<std::size_t>() << " (";
  bool first = true;
  for (const auto& [k, v] : c["compression"].items()) {
    out << (first ? "" : ", ") << k << ": " << v.get<std::uint64_t>();
    first = false;
  }
  out << "), " << bytes_text(c["uncompressed_bytes"]) << " -> " << bytes_text(c["compressed_bytes"]) << std::fixed
      << std::setprecision(2) << " (ratio " << c["ratio"].get<double>() << ")\n";
  if (j["messages"].get<std::uint64_t>() > 0) {
    out << "start:       " << utc(j["start_ns"]) << "\nend:         " << utc(j["end_ns"]) << "\n";
    out << "duration:    " << std::setprecision(3) << j["duration_s"].get<double>()
        << " s recorded (rates below over it)";
    if (j["oldest_ns"].get<std::uint64_t>() < j["start_ns"].get<std::uint64_t>())
      out << "; the file's context (the newest state of each topic, the last commands) reaches back "
          << std::setprecision(1)
          << 1e-9 * static_cast<double>(j["start_ns"].get<std::uint64_t>() - j["oldest_ns"].get<std::uint64_t>())
          << " s before its start";
    out << "\n";
  }
  out << "channels:\n";
  const double dur = j["duration_s"].get<double>();
  for (const auto& ch : j["channels"]) {
    const auto n = ch["messages"].get<std::uint64_t>();
    out << "  (" << std::setw(2) << ch["id"].get<int>() << ") " << std::left << std::setw(28)
        << ch["topic"].get<std::string>() << std::right << std::setw(9) << n << " msgs";
    if (dur > 0) out << " (" << std::setw(8) << std::setprecision(2) << static_cast<double>(n) / dur << " Hz)";
    out << "  : " << ch["schema"].get<std::string>() << " [" << ch["schema_encoding"].get<std::string>() << "/"
        << ch["message_encoding"].get<std::string>() << "]\n";
  }
  if (!j["metadata"].empty()) {
    out << "metadata:\n";
    for (const auto& m : j["metadata"]) {
      out << "  " << m["name"].get<std::string>() << ":";
      for (const auto& [k, v] : m["entries"].items()) out << " " << k << "=" << v.get<std::string>();
      out << "\n";
    }
  }
  if (!j["attachments"].empty()) {
    out << "attachments:\n";
    for (const auto& a : j["attachments"])
      out << "  " << a["name"].get<std::string>() << " (" << a["media_type"].get<std::string>() << ", "
          << a["bytes"].get<std::size_t>() << " bytes)\n";
  }
  for (const auto& p : j["problems"]) out << "problem:     " << p.get<std::string>() << "\n";
}

int record_info(RecordCommand& c, std::ostream& out) {
  mcap::Reader rd(c.file);
  const json j = scan_json(c.file, rd.scan());
  if (c.json) out << j.dump(2) << "\n";
  else print_info(out, j);
  return 0;
}

int record_export(RecordCommand& c, std::ostream& out_default, std::ostream& err) {
  if (c.csv == c.json) throw InputError("record export: give exactly one of --csv, --json");
  mcap::Reader rd(c.file);
  const mcap::Scan& s = rd.scan();
  if (const std::string o = other_idl(s, c.file); !o.empty()) err << "mrac record export: warning: " << o << "\n";
  std::uint16_t channel = 0;
  std::string type, topics;
  for (const auto& [id, ch] : s.channels) {
    topics += (topics.empty() ? "" : ", ") + ch.topic;
    if (ch.topic == c.topic) {
      channel = id;
      const auto sc = s.schemas.find(ch.schema_id);
      type = sc == s.schemas.end() ? "" : sc->second.name;
    }
  }
  if (!channel) throw InputError("--topic " + c.topic + " is not in " + c.file + " (topics: " + topics + ")");
  std::ofstream file;
  if (!c.output.empty()) {
    file.open(c.output);
    if (!file) throw InputError("-o " + c.output + ": cannot open the file for writing");
  }
  std::ostream& out = c.output.empty() ? out_default : file;
  if (c.csv) {
    const auto cols = dds::csv_columns(type);
    for (std::size_t i = 0; i < cols.size(); ++i) out << (i ? "," : "") << cols[i];
    out << "\n";
  }
  std::uint64_t n = 0;
  rd.for_each_message([&](const mcap::MessageView& m) {
    if (m.channel_id != channel) return true;
    if (c.csv) {
      dds::csv_rows(type, m.data, m.size, m.log_time, m.publish_time, out);
    } else {
      json j{{"topic", c.topic}, {"sequence", m.sequence}, {"log_time_ns", m.log_time},
             {"publish_time_ns", m.publish_time}, {"message", dds::decode_json(type, m.data, m.size)}};
      out << j.dump() << "\n";
    }
    ++n;
    return true;
  });
  if (!out) throw std::runtime_error("export: write failed");
  if (!c.output.empty()) std::cerr << "mrac record export: " << n << " messages of " << c.topic << " -> " << c.output << "\n";
  return 0;
}

int record_recover(RecordCommand& c, std::ostream& out) {
  mcap::WriterOptions o;
  o.compression = mcap::parse_compression(c.compression);
  const std::string dest = c.output.empty() ? c.file : c.output;
  const mcap::Scan in = mcap::recover(c.file, dest, o);
  mcap::Reader back(dest);
  out << "mrac record recover: " << c.file << (in.has_summary ? " (already complete)" : " (no summary)") << ": "
      << back.scan().statistics.message_count << " messages in " << back.scan().chunks.size() << " chunks written to "
      << dest << " with a summary";
  if (!in.problems.empty()) out << "; dropped: " << in.problems.front();
  out << "\n";
  return 0;
}

/// The run's spec, configuration and sample rate from its announcement.
struct RunSettings {
  config::ServiceConfig cfg;
  loop::RunSpec spec;
  sim::SimConfig sim;
  double fs = 40000.0;
};
RunSettings settings_of(const RecordedRun& rec, const std::string& file) {
  if (!rec.info)
    throw InputError(file + ": run " + std::to_string(rec.run_id) +
                     " has no announcement (nanomrac/run) in the recording: its settings are unknown");
  RunSettings s;
  s.cfg = dds::from_msg(rec.info->config());
  s.spec = dds::from_msg(rec.info->spec());
  s.sim = sim::from_config(s.cfg, s.spec);
  s.fs = s.sim.estimator.spec.fs;
  return s;
}

}  // namespace

void add_record_command(CLI::App& app, RecordCommand& c) {
  c.sub = app.add_subcommand("record", "read recordings of mrac-recorder (MCAP)");
  c.sub->require_subcommand(1);
  c.info = c.sub->add_subcommand("info", "channels, message counts, time range, compression (like mcap info)");
  c.info->add_option("file", c.file, "the .mcap file")->required();
  c.info->add_flag("--json", c.json, "one JSON object");
  c.exp = c.sub->add_subcommand("export", "one topic's messages decoded (CSV, or JSON lines)");
  c.exp->add_option("file", c.file, "the .mcap file")->required();
  c.exp->add_option("--topic", c.topic, "e.g. nanomrac/samples, nanomrac/theta_c")->required();
  c.exp->add_flag("--csv", c.csv, "CSV (samples: one row per sample)");
  c.exp->add_flag("--json", c.json, "one JSON object per message and line");
  c.exp->add_option("-o,--output", c.output, "the output file (default: stdout)");
  c.recover = c.sub->add_subcommand("recover", "rewrite a file that was not closed (killed recorder) with a summary");
  c.recover->add_option("file", c.file, "the .mcap file")->required();
  c.recover->add_option("-o,--output", c.output, "the output file (default: the file itself, replaced)");
  c.recover->add_option("--compression", c.compression, "zstd | lz4 | none")->capture_default_str();
}

int run_record(RecordCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac record", err, [&]() -> int {
    try {
      if (c.info->parsed()) return record_info(c, out);
      if (c.exp->parsed()) return record_export(c, out, err);
      if (c.recover->parsed()) return record_recover(c, out);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    return 2;
  });
}

void add_report_command(CLI::App& app, ReportCommand& c) {
  c.sub = app.add_subcommand("report", "the figures (Fig. 10, 11) and the tracking table of a recorded run");
  c.sub->add_option("file", c.file, "the .mcap file")->required();
  c.sub->add_option("--run", c.run, "the run id (default: the run with the most samples)");
  c.sub->add_option("--plot", c.plot, "write PREFIX_estimates.png (Fig. 10) and PREFIX_response.png (Fig. 11)");
  c.sub->add_option("--axis", c.axis, "the stage's axis: x, or y (z on a stage of 3 axes) of a raster, move or table run")
      ->capture_default_str()
      ->check(CLI::IsMember({"x", "y", "z"}));
  c.sub->add_flag("--json", c.json, "one JSON object");
}

namespace {

/// What `mrac report` computes from a recorded run: the tracking (last second, and the
/// second before the payload change), the estimates (final, mean of the last second), the
/// truth they are compared with, and the trace of the figures.
struct Report {
  std::size_t n = 0;
  bool change = false;
  double tc = 0;
  loop::TrackingStats last, before;
  control::PlantParameters final_estimate, mean;
  control::PlantParameters truth_before, truth_after;
  bool measured_truth = false;
  std::string truth_definition;
  sim::Trace trace;
};

Report report_of(const RecordedRun& rec, const RunSettings& st) {
  Report rp;
  const std::size_t n = rp.n = rec.y.size();
  const auto fs_k = static_cast<std::uint64_t>(std::llround(st.fs));
  const std::uint64_t k_end = rec.first_k + n;
  const double tc = rp.tc = st.spec.change_time_s;
  const bool change = rp.change = std::isfinite(tc) && tc * st.fs < static_cast<double>(k_end);
  const std::uint64_t k_change = change ? static_cast<std::uint64_t>(std::llround(tc * st.fs)) : k_end;
  loop::TrackingMetrics last(k_end > fs_k ? k_end - fs_k : 0);
  loop::TrackingMetrics before(k_change > fs_k ? k_change - fs_k : 0);
  sim::Trace& tr = rp.trace;
  // Axis y's (z's) initial estimate is its own plant's (sim::stage_scan: its design on its model).
  control::PlantParameters p = rec.axis == 0 ? loop::initial_estimate(st.spec) : st.cfg.stage.axis[rec.axis].before;
  std::size_t ei = 0;
  control::PlantParameters mean{0, 0, 0};
  std::uint64_t nmean = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint64_t k = rec.first_k + i;
    while (ei < rec.slots.size() && rec.slots[ei].k() <= k) {
      p = {rec.slots[ei].b0(), rec.slots[ei].a1(), rec.slots[ei].a0()};
      ++ei;
    }
    last.add(k, rec.r[i], rec.ym[i], rec.y[i]);
    if (k < k_change) before.add(k, rec.r[i], rec.ym[i], rec.y[i]);
    if (k + fs_k >= k_end) {
      mean.b0 += p.b0, mean.a1 += p.a1, mean.a0 += p.a0;
      ++nmean;
    }
    tr.t.push_back(static_cast<double>(k) / st.fs);
    tr.r.push_back(rec.r[i]);
    tr.ym.push_back(rec.ym[i]);
    tr.y.push_back(rec.y[i]);
    tr.b0.push_back(p.b0);
    tr.a1.push_back(p.a1);
    tr.a0.push_back(p.a0);
  }
  if (nmean) mean = {mean.b0 / nmean, mean.a1 / nmean, mean.a0 / nmean};
  rp.last = last.final_window();
  rp.before = before.final_window();
  rp.final_estimate = p;
  rp.mean = mean;
  // Truth: the twin's own values where the plant recorded them, else Table I; another axis's,
  // its plant of the configuration's stage section (the plant records axis x's only).
  const twin::TwinParams tp = sim::twin_params(st.sim);
  rp.truth_before = tp.before, rp.truth_after = tp.after;
  if (rec.axis != 0) {
    rp.truth_before = rp.truth_after = st.cfg.stage.axis[rec.axis].before;
    rp.truth_definition = "axis y's plant of the configuration's stage section (stage.y), without the hysteresis gain";
    return rp;
  }
  for (const auto& t : rec.truth) {
    const control::PlantParameters v{t.b0(), t.a1(), t.a0()};
    if (t.k() < k_change) rp.truth_before = v;
    else rp.truth_after = v;
    rp.measured_truth = true;
  }
  // Not mrac sim's truth: that one is the twin's effective b0 (with the hysteresis gain at
  // the run's amplitude), what the estimates converge to.
  rp.truth_definition =
      std::string(rp.measured_truth ? "the twin stage's Table I nominal values as mrac-plant recorded them (nanomrac/plant/truth)"
                                    : "Table I's nominal values for the run's payload schedule (no nanomrac/plant/truth recorded)") +
      ", without the hysteresis gain that mrac sim's effective truth includes";
  return rp;
}

json report_json(const ReportCommand& c, const RecordedRun& rec, const RunSettings& st, const Report& rp) {
  auto stats = [](const loop::TrackingStats& s) {
    return json{{"samples", s.samples}, {"rmse_um", s.rmse_um}, {"rmse_rel", s.rmse_rel}, {"max_err_um", s.max_err_um},
                {"max_err_rel", s.max_err_rel}};
  };
  auto pj = [](const control::PlantParameters& q) { return json{{"b0", q.b0}, {"a1", q.a1}, {"a0", q.a0}}; };
  json j{{"file", c.file},
         {"run_id", rec.run_id},
         {"axis", c.axis},
         {"experiment", st.spec.name},
         {"clock", dds::to_string(rec.info->clock())},
         {"samples", rp.n},
         {"first_k", rec.first_k},
         {"sample_gaps", rec.sample_gaps},
         {"duration_s", static_cast<double>(rp.n) / st.fs},
         {"tracking_last_second", stats(rp.last)},
         {"tracking_before_change", rp.change ? stats(rp.before) : json(nullptr)},
         {"estimate_final", pj(rp.final_estimate)},
         {"estimate_mean_last_second", pj(rp.mean)},
         {"truth_before", pj(rp.truth_before)},
         {"truth_after", rp.change ? pj(rp.truth_after) : json(nullptr)},
         {"truth_source", rp.measured_truth ? "nanomrac/plant/truth" : rec.axis != 0 ? "stage section" : "Table I"},
         {"truth_definition", rp.truth_definition},
         {"estimates", rec.slots.size()},
         {"theta_c", rec.slots.size()}};
  if (rec.summary)
    j["summary"] = {{"end", dds::to_string(rec.summary->end())}, {"window", rec.summary->window().to_string()},
                    {"rmse_um", rec.summary->rmse_um()}, {"rmse_rel", rec.summary->rmse_rel()},
                    {"max_err_um", rec.summary->max_err_um()}, {"blocks_published", rec.summary->blocks_published()},
                    {"blocks_recorded", rec.blocks}};
  return j;
}

void print_report(const ReportCommand& c, const RecordedRun& rec, const RunSettings& st, const Report& rp,
                  std::ostream& out) {
  out << std::setprecision(4);
  out << "mrac report " << c.file << ": run " << rec.run_id << " (" << st.spec.name << ", " << dds::to_string(rec.info->clock())
      << (rec.axis ? ", axis " + c.axis : std::string()) << "), " << rp.n << " samples = " << static_cast<double>(rp.n) / st.fs
      << " s"
      << (rec.sample_gaps ? " (stopped at a gap in the samples)" : "") << "\n";
  out << "  tracking, e = y - y_m          RMSE (um)   RMSE (%)   max (um)   max (%)\n";
  auto row = [&](const char* name, const loop::TrackingStats& s) {
    out << "  " << std::left << std::setw(30) << name << std::right << std::setw(10) << s.rmse_um << std::setw(11)
        << 100 * s.rmse_rel << std::setw(11) << s.max_err_um << std::setw(10) << 100 * s.max_err_rel << "\n";
  };
  if (rp.change) row("before the change (1 s)", rp.before);
  row(rp.change ? "after the change (last 1 s)" : "last 1 s", rp.last);
  if (rec.summary)
    out << "  the loop's summary (" << rec.summary->window().to_string() << "): RMSE " << rec.summary->rmse_um()
        << " um, max " << rec.summary->max_err_um() << " um, end " << dds::to_string(rec.summary->end()) << "; blocks "
        << rec.blocks << " recorded of " << rec.summary->blocks_published() << " published\n";
  auto line = [&](const char* name, const control::PlantParameters& q) {
    out << "  " << std::left << std::setw(22) << name << std::right << "b0 " << std::setw(10) << q.b0 << "  a1 "
        << std::setw(9) << q.a1 << "  a0 " << std::setw(10) << q.a0 << "\n";
  };
  line("estimate, final", rp.final_estimate);
  line("estimate, last 1 s", rp.mean);
  out << "  truth: " << rp.truth_definition << "\n";
  line("Table I truth, before", rp.truth_before);
  if (rp.change) line("Table I truth, after", rp.truth_after);
  if (!c.plot.empty()) out << "  figures: " << c.plot << "_estimates.png, " << c.plot << "_response.png\n";
}

}  // namespace

int run_report(ReportCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac report", err, [&]() -> int {
    RecordedRun rec;
    RunSettings st;
    try {
      rec = load_run(c.file, c.run, c.axis == "y" ? 1 : c.axis == "z" ? 2 : 0);
      st = settings_of(rec, c.file);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    const int axes = st.spec.axes(st.cfg.stage.axes);
    if (rec.axis >= static_cast<std::uint32_t>(axes))
      throw InputError("--axis = " + c.axis + ": run " + std::to_string(rec.run_id) + " drives " + std::to_string(axes) +
                       (axes == 1 ? " axis (x)" : axes == 2 ? " axes (x, y)" : " axes (x, y, z)"));
    if (!rec.other_idl.empty()) err << "mrac report: warning: " << rec.other_idl << "\n";
    const Report rp = report_of(rec, st);
    if (!c.plot.empty())
      write_figures(c.plot, rp.trace,
                    {st.spec.name, st.spec.amplitude_um, st.spec.fr_hz, rp.change, rp.tc, rp.truth_before, rp.truth_after});
    json j = report_json(c, rec, st, rp);
    // A raster's frames, from its recorded lines (the loop's imager's), on its trajectory.
    if (st.spec.raster()) {
      const sim::ScanConfig sc = sim::scan_config(st.sim);
      const scan::Trajectory traj(sc.trajectory);
      const double pitch = sc.stage.surface ? sc.stage.surface->pitch_um : 0.0;
      json frames = json::array();
      for (const scan::Frame& f : frames_of(rec, st.spec.pixels, st.spec.lines)) {
        frames.push_back(frame_json(f.m, f.trace_meas, traj, pitch));
        frames.back()["lines"] = f.lines.size();
        if (!c.plot.empty()) write_frame_pngs(c.plot, f, traj);
      }
      j["scan"] = {{"lines", rec.lines.size()}, {"lines_per_frame", st.spec.lines}, {"pixels", st.spec.pixels},
                   {"line_rate_hz", st.spec.fr_hz}, {"range_um", 2.0 * st.spec.amplitude_um}, {"frames", frames}};
    }
    if (c.json) {
      out << j.dump(2) << "\n";
    } else {
      print_report(c, rec, st, rp, out);
      if (j.contains("scan")) {
        out << "  scan: " << j["scan"]["lines"] << " lines recorded of " << st.spec.lines << " x " << st.spec.frames
            << " (" << st.spec.pixels << " pixels at " << st.spec.fr_hz << " Hz)\n";
        for (const auto& f : j["scan"]["frames"])
          out << "  frame " << f["frame"] << ": fast-axis RMS error " << f["rms_err_um"] << " um (" << f["rms_err_pct"]
              << " %), trace/retrace mismatch " << f["mismatch_px"] << " px (measured " << f["mismatch_measured_px"]
              << " px), pitch " << f["pitch_um"] << " um, " << f["unsettled"] << " unsettled lines\n";
        if (!c.plot.empty()) out << "  images: " << c.plot << "-frameN-{trace,retrace}-{cmd,meas}.png\n";
      }
    }
    return 0;
  });
}

void add_replay_command(CLI::App& app, ReplayCommand& c) {
  c.sub = app.add_subcommand("replay", "feed a recorded run's r, u, y to an estimator with other settings (what-if)");
  c.sub->add_option("file", c.file, "the .mcap file")->required();
  c.sub->add_option("--run", c.run, "the run id (default: the run with the most samples)");
  add_estimator_flags(c.sub, c.est, FlagDefaults::kRecorded);
  c.sub->add_option("--theta-delay", c.theta_delay, "D of valid_from = k + D (default: the recorded value)");
  c.sub->add_option("--every", c.every_s, "print a row every this many seconds")->capture_default_str();
  c.sub->add_option("--csv", c.csv, "write every slot: k, recorded and replayed b0, a1, a0");
  c.sub->add_option("--plot", c.plot, "write PREFIX_replay.png: recorded and replayed estimates");
  c.sub->add_flag("--json", c.json, "one JSON object");
  c.sub->add_flag("--expect-identical", c.expect_identical,
                  "exit 3 unless every recorded estimate and theta_c is reproduced bit for bit");
}

namespace {

estimation::ReplayInput replay_input(const RecordedRun& rec) {
  estimation::ReplayInput in;
  in.first_k = rec.first_k;
  in.u = &rec.u;
  in.y = &rec.y;
  for (const auto& e : rec.slots) in.estimates.push_back({e.k(), {e.b0(), e.a1(), e.a0()}});
  for (const auto& t : rec.slots) {
    estimation::RecordedTheta r{t.sequence_number(), t.valid_from(), {}};
    for (int q = 0; q < control::kThetaSize; ++q) r.theta.theta1[q] = t.theta1()[q], r.theta.theta2[q] = t.theta2()[q];
    r.theta.theta3 = t.theta3();
    r.theta.c0 = t.c0();
    in.theta.push_back(r);
  }
  return in;
}

void write_replay_csv(const std::string& path, const estimation::ReplayResult& res, double fs) {
  std::ofstream f(path);
  if (!f) throw InputError("--csv " + path + ": cannot open the file for writing");
  f << "k,t_s,recorded_b0,recorded_a1,recorded_a0,replay_b0,replay_a1,replay_a0\n" << std::setprecision(17);
  for (const auto& s : res.slots) {
    f << s.k << ',' << static_cast<double>(s.k) / fs << ',';
    if (s.recorded) f << s.recorded->p.b0 << ',' << s.recorded->p.a1 << ',' << s.recorded->p.a0 << ',';
    else f << ",,,";
    f << s.replayed.b0 << ',' << s.replayed.a1 << ',' << s.replayed.a0 << '\n';
  }
}

void write_replay_plot(const std::string& prefix, const estimation::ReplayResult& res, double fs, std::uint64_t run_id,
                       estimation::LawKind law) {
  const TempFile data("mrac-replay");
  {
    std::ofstream f(data.path());
    f << std::setprecision(10);
    const std::size_t every = std::max<std::size_t>(1, res.slots.size() / 20000);
    for (std::size_t i = 0; i < res.slots.size(); i += every) {
      const auto& s = res.slots[i];
      const control::PlantParameters r = s.recorded ? s.recorded->p : control::PlantParameters{NAN, NAN, NAN};
      f << static_cast<double>(s.k) / fs << ' ' << r.b0 << ' ' << r.a1 << ' ' << r.a0 << ' ' << s.replayed.b0 << ' '
        << s.replayed.a1 << ' ' << s.replayed.a0 << '\n';
    }
  }
  std::ostringstream g;
  const std::string q = gnuplot_quote(data.path());
  g << "set terminal pngcairo size 900,800 font 'Sans,10'\nset grid\nset output " << gnuplot_quote(prefix + "_replay.png")
    << "\nset multiplot layout 3,1 title 'Replay of run " << run_id << ": recorded (solid) and replayed with "
    << estimation::to_string(law) << " law (dashed)'\n";
  const char* names[3] = {"b_0 (um/s^2V)", "a_1 (1/s)", "a_0 (1/s^2)"};
  for (int i = 0; i < 3; ++i)
    g << (i == 2 ? "set xlabel 'time (s)'\n" : "") << "set ylabel '" << names[i] << "'\nplot " << q << " using 1:"
      << 2 + i << " with lines lw 1.5 title 'recorded', " << q << " using 1:" << 5 + i
      << " with lines dt 2 lw 1.5 title 'replay'\n";
  g << "unset multiplot\n";
  run_gnuplot(g.str());
}

json replay_json(const ReplayCommand& c, const RecordedRun& rec, const estimation::EstimatorConfig& ecfg,
                 const estimation::ReplayResult& res) {
  const control::PlantParameters& fin = res.final_estimate;
  json j{{"file", c.file},
         {"run_id", rec.run_id},
         {"law", estimation::to_string(ecfg.law.kind)},
         {"prefilter", estimation::to_string(ecfg.prefilter.kind)},
         {"gamma", {ecfg.law.gamma[0], ecfg.law.gamma[1], ecfg.law.gamma[2]}},
         {"samples", rec.y.size()},
         {"slots", res.slots.size()},
         {"recorded_estimates", rec.slots.size()},
         {"matched", res.matched},
         {"identical", res.identical},
         {"theta_c_recorded", rec.slots.size()},
         {"theta_c_identical", res.theta_identical},
         {"all_identical", res.all_identical},
         {"max_rel_diff", {{"b0", res.max_rel[0]}, {"a1", res.max_rel[1]}, {"a0", res.max_rel[2]}}},
         {"final_replay", {{"b0", fin.b0}, {"a1", fin.a1}, {"a0", fin.a0}}},
         {"restarts", res.restarts}};
  if (!rec.slots.empty())
    j["final_recorded"] = {{"b0", rec.slots.back().b0()}, {"a1", rec.slots.back().a1()}, {"a0", rec.slots.back().a0()}};
  return j;
}

void print_replay(const ReplayCommand& c, const RecordedRun& rec, const estimation::EstimatorConfig& ecfg,
                  const estimation::ReplayResult& res, double fs, std::ostream& out) {
  out << "mrac replay " << c.file << ": run " << rec.run_id << ", " << rec.y.size() << " samples into the "
      << estimation::to_string(ecfg.law.kind) << " law (prefilter " << estimation::to_string(ecfg.prefilter.kind)
      << ", Gamma " << ecfg.law.gamma[0] << "," << ecfg.law.gamma[1] << "," << ecfg.law.gamma[2] << ")\n";
  out << "       t (s)    recorded b0          a1            a0      replay b0          a1            a0\n";
  const auto every = static_cast<std::uint64_t>(std::max(1.0, std::llround(c.every_s * fs) * 1.0));
  std::uint64_t next = 0;
  out << std::setprecision(6);
  for (const auto& s : res.slots) {
    if (s.k + 1 < next && &s != &res.slots.back()) continue;
    next = s.k + 1 + every;
    out << std::setw(12) << static_cast<double>(s.k) / fs;
    if (s.recorded)
      out << std::setw(15) << s.recorded->p.b0 << std::setw(12) << s.recorded->p.a1 << std::setw(14) << s.recorded->p.a0;
    else out << std::setw(41) << "-";
    out << std::setw(15) << s.replayed.b0 << std::setw(12) << s.replayed.a1 << std::setw(14) << s.replayed.a0 << "\n";
  }
  out << "  estimates: " << res.identical << " of " << rec.slots.size() << " recorded reproduced bit for bit ("
      << res.matched << " at the same k); theta_c: " << res.theta_identical << " of " << rec.slots.size()
      << "; max relative difference b0 " << res.max_rel[0] << ", a1 " << res.max_rel[1] << ", a0 " << res.max_rel[2]
      << "\n";
  out << "  " << (res.all_identical ? "identical to the recording" : "differs from the recording") << "\n";
}

}  // namespace

int run_replay(ReplayCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac replay", err, [&]() -> int {
    RecordedRun rec;
    RunSettings st;
    estimation::EstimatorConfig ecfg;
    control::PlantParameters p0;
    std::uint64_t d = 0;
    try {
      rec = load_run(c.file, c.run);
      if (!rec.other_idl.empty()) err << "mrac replay: warning: " << rec.other_idl << "\n";
      st = settings_of(rec, c.file);
      ecfg = sim::estimator_config(st.sim);
      apply_estimator_flags(c.sub, c.est, false, ecfg, st.spec);
      estimation::validate(ecfg);
      p0 = loop::initial_estimate(st.spec);
      d = static_cast<std::uint64_t>(c.sub->count("--theta-delay") ? c.theta_delay : st.sim.theta_delay);
      if (c.every_s <= 0) throw std::invalid_argument("--every " + std::to_string(c.every_s) + " must be > 0");
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    if (!rec.estimator_commands.empty())
      err << "mrac replay: warning: the recording holds " << rec.estimator_commands.size()
          << " freeze/resume/reset command(s); the replay does not apply them (the sample they took effect at is not "
             "recorded), so its estimates differ from the recorded ones after the first\n";
    const estimation::ReplayInput in = replay_input(rec);
    const estimation::ReplayResult res =
        estimation::replay(in, ecfg, p0, st.spec.adapt, static_cast<std::uint64_t>(ecfg.map_every), d);
    if (!c.csv.empty()) write_replay_csv(c.csv, res, st.fs);
    if (!c.plot.empty()) write_replay_plot(c.plot, res, st.fs, rec.run_id, ecfg.law.kind);
    if (c.json) out << replay_json(c, rec, ecfg, res).dump(2) << "\n";
    else print_replay(c, rec, ecfg, res, st.fs, out);
    return c.expect_identical && !res.all_identical ? 3 : 0;
  });
}

}  // namespace nanomrac::cli
