// Command round trips over DDS on loopback: publish -> reply received, for configure,
// start run and stop run, against running daemons (tests/bench/command_rtt.sh starts
// them). Numbers, not a test. Usage: bench_commands [cycles=100]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <vector>

#include "config/service_config.hpp"
#include "dds/command_client.hpp"
#include "dds/convert.hpp"

namespace msg = nanomrac::msg;
namespace nd = nanomrac::dds;
using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  const int cycles = argc > 1 ? std::atoi(argv[1]) : 100;
  nd::Participant part(-1, "bench-commands");
  nd::CommandClient client(part, "bench-commands");
  if (!client.wait_for_services(2, std::chrono::seconds(20))) {
    std::fprintf(stderr, "bench_commands: no mrac-loop and mrac-estimator on this domain\n");
    return 1;
  }
  nanomrac::config::ServiceConfig cfg;
  cfg.loop.daq = nanomrac::config::LoopSettings::Daq::kTwin;
  cfg.loop.clock = nanomrac::config::LoopSettings::Clock::kLockstep;
  nanomrac::loop::RunSpec spec = nanomrac::loop::preset("stationary-1");
  spec.duration_s = 0;  // until stopped
  std::map<std::string, std::vector<double>> ms;
  auto timed = [&](msg::Command c) {
    const auto t0 = Clock::now();
    const auto r = client.call(c, nd::responder_for(c.kind(), true), std::chrono::seconds(10));
    const double dt = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    if (!r || !r->accepted()) {
      std::fprintf(stderr, "bench_commands: %s: %s\n", nd::to_string(c.kind()), r ? r->reason().to_string().c_str() : "no reply");
      std::exit(1);
    }
    ms[nd::to_string(c.kind())].push_back(dt);
  };
  for (int i = 0; i < cycles; ++i) {
    msg::Command c = client.make(msg::CMD_CONFIGURE);
    c.config(nd::to_msg(cfg));
    timed(c);
    msg::Command s = client.make(msg::CMD_START_RUN);
    s.spec(nd::to_msg(spec));
    timed(s);
    timed(client.make(msg::CMD_STOP_RUN));
  }
  std::printf("%-10s %6s %8s %8s %8s  (ms, publish -> reply, %d cycles)\n", "command", "n", "p50", "p99", "max", cycles);
  for (auto& [name, v] : ms) {
    std::sort(v.begin(), v.end());
    auto q = [&](double p) { return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))]; };
    std::printf("%-10s %6zu %8.2f %8.2f %8.2f\n", name.c_str(), v.size(), q(0.5), q(0.99), v.back());
  }
  return 0;
}
