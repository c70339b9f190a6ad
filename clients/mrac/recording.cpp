#include "recording.hpp"

#include <limits>

#include <algorithm>
#include <map>
#include <stdexcept>

#include "dds/convert.hpp"
#include "dds/json.hpp"
#include "dds/topics.hpp"
#include "idl/idl_text.hpp"

namespace nanomrac::cli {

namespace {
// run id -> samples seen, for choosing the file's run.
std::uint64_t busiest_run(const mcap::Reader& rd, std::uint16_t samples_ch) {
  std::map<std::uint64_t, std::uint64_t> n;
  rd.for_each_message([&](const mcap::MessageView& m) {
    msg::SampleBlock b;
    if (m.channel_id == samples_ch && dds::decode(m.data, m.size, b)) n[b.run_id()] += b.count();
    return true;
  });
  std::uint64_t best = 0, most = 0;
  for (auto [id, c] : n)
    if (c > most) best = id, most = c;
  return best;
}
}  // namespace

std::string other_idl(const mcap::Scan& s, const std::string& path) {
  std::string types;
  for (const auto& [id, sc] : s.schemas)
    if (sc.encoding == "omgidl" && sc.data != msg::idl_text()) types += (types.empty() ? "" : ", ") + sc.name;
  if (types.empty()) return {};
  return path + " was recorded with another idl/nanomrac.idl than this build's (" + types +
         "): its messages may decode differently here; the nanomrac that made it, or a reader of the file's own "
         "omgidl schema (Foxglove), decodes them as they were";
}

RecordedRun load_run(const std::string& path, std::uint64_t run_id, std::uint32_t axis) {
  mcap::Reader rd(path);
  RecordedRun out;
  out.axis = axis;
  out.scan = rd.scan();
  out.other_idl = other_idl(out.scan, path);
  std::map<std::string, std::uint16_t> ch;
  for (const auto& [id, c] : out.scan.channels) ch[c.topic] = id;
  auto id_of = [&](const dds::topics::Topic& t) {
    auto it = ch.find(t.name);
    return it == ch.end() ? std::uint16_t(0) : it->second;
  };
  const std::uint16_t c_samples = id_of(dds::topics::kSamples), c_theta = id_of(dds::topics::kThetaC), c_truth = id_of(dds::topics::kPlantTruth),
                      c_run = id_of(dds::topics::kRun), c_sum = id_of(dds::topics::kRunSummary),
                      c_cmd = id_of(dds::topics::kCommand), c_line = id_of(dds::topics::kScanLine);
  if (c_samples == 0) throw std::invalid_argument(path + ": no channel " + dds::topics::kSamples.name);
  out.run_id = run_id ? run_id : busiest_run(rd, c_samples);
  std::map<std::uint64_t, msg::SampleBlock> blocks;  // by first_k: in order, duplicates once
  bool active_seen = false;
  rd.for_each_message([&](const mcap::MessageView& m) {
    if (m.channel_id == c_samples) {
      msg::SampleBlock b;
      // The axis asked for (each axis's blocks are a sequence of their own).
      if (dds::decode(m.data, m.size, b) && b.run_id() == out.run_id && b.axis() == axis && blocks.emplace(b.first_k(), b).second)
        ++out.blocks;
    } else if (m.channel_id == c_theta) {
      msg::ControllerParams t;
      if (dds::decode(m.data, m.size, t) && t.run_id() == out.run_id && t.axis() == axis)
        for (std::size_t i = 0; i < dds::slot_count(t); ++i) out.slots.push_back(t.slots()[i]);
    } else if (c_line != 0 && m.channel_id == c_line) {
      msg::ScanLine l;
      if (dds::decode(m.data, m.size, l) && l.run_id() == out.run_id) out.lines.emplace(l.line(), l);
    } else if (m.channel_id == c_truth) {
      msg::PlantTruth t;
      if (dds::decode(m.data, m.size, t) && t.run_id() == out.run_id) out.truth.push_back(t);
    } else if (m.channel_id == c_run) {
      msg::RunInfo r;
      // The announcement (active) carries what the run ran with; an inactive one only
      // fills in when the file missed it.
      if (dds::decode(m.data, m.size, r) && r.run_id() == out.run_id && (r.active() || !active_seen)) {
        out.info = r;
        active_seen = active_seen || r.active();
      }
    } else if (m.channel_id == c_sum) {
      msg::RunSummary s;
      if (dds::decode(m.data, m.size, s) && s.run_id() == out.run_id) out.summary = s;
    } else if (m.channel_id == c_cmd) {
      msg::Command c;
      if (dds::decode(m.data, m.size, c) &&
          (c.kind() == msg::CMD_FREEZE_ADAPTATION || c.kind() == msg::CMD_RESUME_ADAPTATION ||
           c.kind() == msg::CMD_RESET_ESTIMATOR) &&
          m.log_time >= out.scan.statistics.message_start_time)
        out.estimator_commands.push_back(c);
    }
    return true;
  });
  if (blocks.empty())
    throw std::invalid_argument(path + ": no samples of run " + std::to_string(out.run_id) +
                                (axis == 0 ? std::string() : std::string(" on axis ") + (axis == 1 ? "y" : "z")) +
                                " in the recording");
  out.first_k = blocks.begin()->first;
  std::uint64_t next = out.first_k;
  for (const auto& [k0, b] : blocks) {
    if (k0 + b.count() <= next) continue;  // already covered
    if (k0 > next) {
      // A gap: the estimator saw one too; keep the indices exact by stopping here.
      ++out.sample_gaps;
      break;
    }
    for (std::uint32_t i = static_cast<std::uint32_t>(next - k0); i < b.count(); ++i) {
      out.r.push_back(b.r()[i]);
      out.ym.push_back(b.y_m()[i]);
      out.y.push_back(b.y()[i]);
      out.u.push_back(b.u()[i]);
    }
    next = k0 + b.count();
  }
  // The samples end before the run's did (its summary's count): the last blocks never reached
  // the recorder (it closes a run's file when they have not arrived 12 s after the summary) —
  // a gap too, never a silently shorter run.
  if (out.sample_gaps == 0 && out.summary && next < out.summary->samples()) ++out.sample_gaps;
  // A message recorded twice (the recorder's context and the live one) gives its slots once.
  std::stable_sort(out.slots.begin(), out.slots.end(),
                   [](const auto& a, const auto& b) { return a.sequence_number() < b.sequence_number(); });
  out.slots.erase(std::unique(out.slots.begin(), out.slots.end(),
                              [](const auto& a, const auto& b) { return a.sequence_number() == b.sequence_number(); }),
                  out.slots.end());
  return out;
}

std::vector<scan::Frame> frames_of(const RecordedRun& rec, int pixels, int lines) {
  std::map<std::uint32_t, scan::Frame> frames;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const auto& [n, l] : rec.lines) {
    auto [it, fresh] = frames.try_emplace(l.frame());
    scan::Frame& f = it->second;
    if (fresh) {
      for (scan::Image* im : {&f.trace_cmd, &f.retrace_cmd, &f.trace_meas, &f.retrace_meas}) {
        im->pixels = pixels;
        im->lines = lines;
        im->v.assign(static_cast<std::size_t>(pixels) * lines, nan);
      }
      f.m.frame = l.frame();
    }
    if (static_cast<int>(l.row()) >= lines || static_cast<int>(l.pixels()) != pixels) continue;
    for (int p = 0; p < pixels; ++p) {
      f.trace_cmd.at(l.row(), p) = l.trace_cmd()[p];
      f.retrace_cmd.at(l.row(), p) = l.retrace_cmd()[p];
      f.trace_meas.at(l.row(), p) = l.trace_meas()[p];
      f.retrace_meas.at(l.row(), p) = l.retrace_meas()[p];
    }
    scan::LineMetrics m;
    m.line = l.line();
    m.frame = l.frame();
    m.row = l.row();
    m.linear_samples = l.linear_samples();
    m.rms_err_um = l.rms_err_um();
    m.max_err_um = l.max_err_um();
    m.rms_err_pct = l.rms_err_pct();
    m.max_err_pct = l.max_err_pct();
    m.settle_s = l.settle_s();
    m.settled = l.settled();
    f.lines.push_back(m);
    if (l.frame_complete()) {
      scan::FrameMetrics& fm = f.m;
      fm.rms_err_um = l.frame_rms_err_um();
      fm.max_err_um = l.frame_max_err_um();
      fm.rms_err_pct = l.frame_rms_err_pct();
      fm.max_err_pct = l.frame_max_err_pct();
      fm.settle_mean_s = l.frame_settle_mean_s();
      fm.settle_max_s = l.frame_settle_max_s();
      fm.unsettled = l.frame_unsettled();
      fm.mismatch_px = l.frame_mismatch_px();
      fm.mismatch_measured_px = l.frame_mismatch_measured_px();
      fm.usable_fraction = l.frame_usable_fraction();
    }
  }
  std::vector<scan::Frame> out;
  for (auto& [n, f] : frames) out.push_back(std::move(f));
  return out;
}

}  // namespace nanomrac::cli
