#include "readiness.hpp"

#include <optional>
#include <ostream>
#include <sstream>
#include <string>
#include <thread>

#include "dds/convert.hpp"
#include "idl/nanomracPubSubTypes.h"

namespace nanomrac::cli {

namespace {
bool among(const std::string& list, const std::string& id) {
  if (id.empty()) return false;
  std::istringstream in(list);
  for (std::string w; in >> w;)
    if (w == id) return true;
  return false;
}
}  // namespace

int wait_ready(const char* who, dds::Participant& part, dds::CommandClient& client, int services, LoopNeeds needs,
               std::chrono::milliseconds timeout, std::ostream& err, const std::function<std::string()>& still_ok,
               Unmet* unmet) {
  Unmet none;
  Unmet& u = unmet ? *unmet : none;
  u = Unmet{};
  using Clock = std::chrono::steady_clock;
  const auto end = Clock::now() + timeout;
  const double secs = static_cast<double>(timeout.count()) / 1000.0;
  // Made first, so that they match while the services are awaited.
  std::optional<dds::Reader<msg::LoopStatus>> status;
  std::optional<dds::Reader<msg::NodeStatus>> nodes;
  std::optional<dds::Reader<msg::RecorderStatus>> recorder;
  const bool loop = needs.plant || needs.estimator || needs.recorder;
  if (loop) status.emplace(part, dds::topics::kLoopStatus);
  if (needs.recorder) {
    nodes.emplace(part, dds::topics::kNodeStatus);
    recorder.emplace(part, dds::topics::kRecorderStatus);
  }
  auto broken = [&]() -> std::string { return still_ok ? still_ok() : std::string(); };
  while (!client.wait_for_services(services, std::chrono::milliseconds(100))) {
    if (const std::string why = broken(); !why.empty()) {
      err << who << ": " << why << "\n";
      return 5;
    }
    if (Clock::now() > end) {
      u.services = true;
      err << who << ": fewer than " << services << " services answer commands on domain " << part.domain() << " after "
          << secs << " s\n";
      return 5;
    }
  }
  if (!loop) return 0;
  std::optional<msg::LoopStatus> last;
  std::optional<msg::RecorderStatus> rec;
  std::string loop_id, estimator_id;  // their participants, from their statuses' writers
  auto recorder_ok = [&] {
    return !needs.recorder ||
           (rec && among(rec->sources().to_string(), loop_id) && (!needs.estimator || among(rec->sources().to_string(), estimator_id)));
  };
  while (Clock::now() < end) {
    if (const std::string why = broken(); !why.empty()) {
      err << who << ": " << why << "\n";
      return 5;
    }
    eprosima::fastdds::dds::SampleInfo info;
    if (nodes) {
      msg::NodeStatus n;
      while (nodes->take(n, info))
        if (n.node().to_string() == "mrac-estimator") estimator_id = dds::participant_of(dds::writer_id(info));
      msg::RecorderStatus r;
      while (recorder->take(r)) rec = r;
    }
    msg::LoopStatus s;
    if (!status->take(s, info, std::chrono::microseconds(100000))) continue;
    loop_id = dds::participant_of(dds::writer_id(info));
    last = s;
    if ((!needs.plant || s.plant_matched()) && (!needs.estimator || s.estimator_matched()) && recorder_ok()) return 0;
  }
  std::string missing;
  u.loop.plant = needs.plant && !(last && last->plant_matched());
  u.loop.estimator = needs.estimator && !(last && last->estimator_matched());
  u.loop.recorder = !recorder_ok();
  if (u.loop.plant) missing = "the loop has no mrac-plant on its DAQ topics (DaqCommand, DaqSample)";
  if (u.loop.estimator)
    missing += std::string(missing.empty() ? "" : "; ") + "the loop has no estimator reading its samples and writing its theta_c";
  if (u.loop.recorder)
    missing += std::string(missing.empty() ? "" : "; ") + "the recorder does not read " +
               (!rec ? std::string("anything (no recorder status arrived)")
                     : !among(rec->sources().to_string(), loop_id) ? std::string("the loop's writers")
                                                       : std::string("the estimator's writers"));
  err << who << ": " << missing << " on domain " << part.domain() << " after " << secs << " s; "
      << (last ? std::string("the loop's last status: ") + dds::to_string(last->state()) + ", plant_matched " +
                     (last->plant_matched() ? "true" : "false") + ", estimator_matched " +
                     (last->estimator_matched() ? "true" : "false")
               : std::string("no loop status arrived"))
      << "\n";
  return 5;
}

}  // namespace nanomrac::cli
