#pragma once
// When a stack is up, by the services' own word: `services` of them answer commands
// (their command readers and reply writers matched), and the loop's status says it has
// what its runs need: with `plant`, a mrac-plant on its DAQ topics (LoopStatus.plant_matched),
// with `estimator`, an estimator reading its samples and writing its theta_c
// (LoopStatus.estimator_matched); with `recorder`, the recorder reading the loop's (and,
// with `estimator`, the estimator's) writers (RecorderStatus.sources). Each pair of DDS participants discovers — and with DDS
// Security authenticates — the other on its own, so the services answering says nothing of
// the loop and the plant or the loop and the estimator. `mrac ctl wait|run` and `mrac
// stack up|wait` wait with it.
#include <chrono>
#include <functional>
#include <iosfwd>

#include "dds/command_client.hpp"
#include "dds/dds.hpp"

namespace nanomrac::cli {

/// 0 once up; 5 at the deadline, having said on `err` ("<who>: ...") what it waited for and
/// what it saw.
/// `still_ok` (if given) is asked while waiting: a non-empty answer (a service died) ends
/// the wait at once with 5 and that answer.
/// `unmet` (if given) says, after a 5, which of them was not met: `services` (fewer
/// answered), or the loop's needs not met (a launcher restarts only that side: mrac stack up).
struct LoopNeeds {
  bool plant = false, estimator = false, recorder = false;
};
struct Unmet {
  bool gateway = false;  // mrac stack: everything else up, the gateway not serving (its own status)
  bool services = false;
  LoopNeeds loop;
};
int wait_ready(const char* who, dds::Participant& part, dds::CommandClient& client, int services, LoopNeeds needs,
               std::chrono::milliseconds timeout, std::ostream& err,
               const std::function<std::string()>& still_ok = {}, Unmet* unmet = nullptr);

}  // namespace nanomrac::cli
