#include "recording.hpp"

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

RecordedRun load_run(const std::string& path, std::uint64_t run_id) {
  mcap::Reader rd(path);
  RecordedRun out;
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
                      c_cmd = id_of(dds::topics::kCommand);
  if (c_samples == 0) throw std::invalid_argument(path + ": no channel " + dds::topics::kSamples.name);
  out.run_id = run_id ? run_id : busiest_run(rd, c_samples);
  std::map<std::uint64_t, msg::SampleBlock> blocks;  // by first_k: in order, duplicates once
  bool active_seen = false;
  rd.for_each_message([&](const mcap::MessageView& m) {
    if (m.channel_id == c_samples) {
      msg::SampleBlock b;
      if (dds::decode(m.data, m.size, b) && b.run_id() == out.run_id && blocks.emplace(b.first_k(), b).second)
        ++out.blocks;
    } else if (m.channel_id == c_theta) {
      msg::ControllerParams t;
      if (dds::decode(m.data, m.size, t) && t.run_id() == out.run_id)
        for (std::size_t i = 0; i < dds::slot_count(t); ++i) out.slots.push_back(t.slots()[i]);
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
    throw std::invalid_argument(path + ": no samples of run " + std::to_string(out.run_id) + " in the recording");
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

}  // namespace nanomrac::cli
