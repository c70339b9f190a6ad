// The floor under the lockstep DAQ (issue 21): a ping-pong of the DAQ's own messages —
// DaqCommand out, DaqSample back, on the DAQ's topics with their QoS profiles — between two
// processes, without the loop, the estimator or the twin: how many round trips a second this
// transport and this host allow. The ping side waits for each answer as the loop's DDS DAQ
// does (services/loop/daq.cpp: the sample taken on Fast DDS's receive thread by a listener,
// an atomic polled with yields), so that the lockstep loop on the same transport is compared
// with what its DAQ could do at best. tests/bench/daq_floor.sh runs it on each transport,
// open and secured, next to a lockstep run, and prints the ratio. Numbers, not a test.
//
//   bench_daq_floor pong DOMAIN PROFILE        answer every command with a sample of its k
//   bench_daq_floor ping DOMAIN PROFILE N      N round trips (after 2 000 of warm-up); prints
//                                              one JSON line: round trips per second and the
//                                              round trip's p50, p99 and max in microseconds
// PROFILE: a participant profile of deploy/dds/profiles.xml (nanomrac_participant: UDPv4;
// nanomrac_participant_shm: Fast DDS's defaults, shared memory on one host).
// $NANOMRAC_DDS_SECURITY = DIR:IDENTITY secures it (ping as `loop`, pong as `plant`).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include <pthread.h>

#include "dds/dds.hpp"
#include "dds/topics.hpp"
#include "idl/nanomracPubSubTypes.h"

namespace nd = nanomrac::dds;
namespace msg = nanomrac::msg;
namespace fdds = eprosima::fastdds::dds;
using Clock = std::chrono::steady_clock;

namespace {

// pong: each command answered from the receive thread, as mrac-plant serves its DAQ.
class Pong : public fdds::DataReaderListener {
 public:
  Pong(nd::Participant& p) : in_(p, nd::topics::kDaqCommand, this), out_(p, nd::topics::kDaqSample) {}
  ~Pong() override { in_.get()->set_listener(nullptr); }
  void on_data_available(fdds::DataReader*) override {
    msg::DaqCommand c;
    while (in_.take(c)) {
      msg::DaqSample s;
      s.run_id(c.run_id());
      s.k(c.k());
      s.y(c.u());
      (void)out_.write(s);
    }
  }

 private:
  nd::Reader<msg::DaqCommand> in_;
  nd::Writer<msg::DaqSample> out_;
};

// ping: the answer's k in an atomic, set by the listener.
class Ping : public fdds::DataReaderListener {
 public:
  Ping(nd::Participant& p) : out_(p, nd::topics::kDaqCommand), in_(p, nd::topics::kDaqSample, this) {}
  ~Ping() override { in_.get()->set_listener(nullptr); }
  void on_data_available(fdds::DataReader*) override {
    msg::DaqSample s;
    while (in_.take(s)) ready_.store(s.k(), std::memory_order_release);
  }
  // The pong reads our commands (the writer's wait); its answers reach us is the first
  // round trip's to find (a writer can match before its reader: warm-up, below).
  bool wait_ready(std::chrono::milliseconds timeout) const { return out_.wait_matched(1, timeout); }
  // One round trip of k; false after 5 s without the answer.
  bool round_trip(std::uint64_t k) {
    msg::DaqCommand c;
    c.run_id(1);
    c.k(k);
    c.u(0.5);
    c.start(false);
    if (!out_.write(c)) return false;
    // As the loop's DAQ: the command sent again after 20 ms without its answer (best effort,
    // and the pong's writer may match our reader after our writer matched its reader).
    const auto end = Clock::now() + std::chrono::seconds(5);
    auto resend = Clock::now() + std::chrono::milliseconds(20);
    while (ready_.load(std::memory_order_acquire) != k) {
      const auto now = Clock::now();
      if (now > end) return false;
      if (now >= resend) {
        (void)out_.write(c);
        resend = now + std::chrono::milliseconds(20);
      }
      std::this_thread::yield();
    }
    return true;
  }

 private:
  nd::Writer<msg::DaqCommand> out_;
  nd::Reader<msg::DaqSample> in_;
  std::atomic<std::uint64_t> ready_{UINT64_MAX};
};

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4 || (std::string(argv[1]) == "ping" && argc < 5)) {
    std::fprintf(stderr, "usage: bench_daq_floor pong|ping DOMAIN PROFILE [N]\n");
    return 2;
  }
  const std::string mode = argv[1];
  const int domain = std::atoi(argv[2]);
  const std::string profile = argv[3];
  // The pong ends on SIGTERM or SIGINT, taken by sigwait (blocked before Fast DDS's threads
  // start, so that none of them takes it).
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGTERM);
  sigaddset(&stop, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  try {
    nd::Participant part(domain, mode == "pong" ? "mrac-plant" : "mrac-loop", profile);
    if (mode == "pong") {
      Pong pong(part);
      int sig = 0;
      sigwait(&stop, &sig);
      return 0;
    }
    const long n = std::atol(argv[4]);
    Ping ping(part);
    if (!ping.wait_ready(std::chrono::seconds(60))) {
      std::fprintf(stderr, "bench_daq_floor: no pong matched within 60 s\n");
      return 3;
    }
    std::uint64_t k = 0;
    // Warm-up, and the first answers' matching (a writer can match before its reader).
    for (int i = 0; i < 2000; ++i)
      if (!ping.round_trip(k++)) {
        std::fprintf(stderr, "bench_daq_floor: no answer to round trip %llu\n", static_cast<unsigned long long>(k - 1));
        return 3;
      }
    std::vector<double> us;
    us.reserve(static_cast<std::size_t>(n));
    const auto t0 = Clock::now();
    for (long i = 0; i < n; ++i) {
      const auto a = Clock::now();
      if (!ping.round_trip(k++)) {
        std::fprintf(stderr, "bench_daq_floor: no answer to round trip %llu\n", static_cast<unsigned long long>(k - 1));
        return 3;
      }
      us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - a).count());
    }
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    std::sort(us.begin(), us.end());
    const auto at = [&](double q) { return us[static_cast<std::size_t>(q * static_cast<double>(us.size() - 1))]; };
    std::printf("{\"profile\": \"%s\", \"secured\": %s, \"round_trips\": %ld, \"per_s\": %.0f, \"p50_us\": %.1f, "
                "\"p99_us\": %.1f, \"max_us\": %.1f}\n",
                profile.c_str(), part.secured() ? "true" : "false", n, static_cast<double>(n) / s, at(0.5), at(0.99),
                us.back());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_daq_floor: %s\n", e.what());
    return 1;
  }
}
