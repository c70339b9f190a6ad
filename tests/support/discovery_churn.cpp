// A participant churn aimed at Fast DDS 2.9's PDP lease check (issue 18: mrac-loop aborted in
// PDP::check_remote_participant_liveliness, "assert(GUID_t::unknown() != remote_participant->
// m_guid)", during a flood seconds after a participant left). That check runs on the timed-event
// thread for each remote participant at its announced lease; a participant that leaves (goodbye)
// or is dropped (lease expired) is returned to the proxy pool with its GUID cleared. Peers that
// announce a lease of a few milliseconds make that event fire constantly, so each removal has
// the most chances to meet it: beside an unsupervised service (--no-supervise) this aborts it in
// well under a minute, secured or not (discovery precedes authentication), and it aborts some of
// its own workers the same way. Used by Recovery.TheServicesSurviveADiscoveryStorm and
// tests/bench/discovery_storm.sh.
//   discovery_churn DOMAIN SECONDS [PROCS=4] [LEASE_MS=5]
// Each of PROCS forked workers creates and deletes participants in a loop, announcing LEASE_MS;
// every third worker's participant is SIGKILLed with its process instead (no goodbye: the peers
// drop it when its lease runs out). With $NANOMRAC_DDS_PROFILES set it uses the services' open
// loopback profile (what any local process can do on an open domain), else Fast DDS's defaults.
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <thread>
#include <vector>

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>

namespace fdds = eprosima::fastdds::dds;

namespace {

// The services' open loopback profile when $NANOMRAC_DDS_PROFILES names the profiles file (the
// churn then reaches services bound to loopback), else Fast DDS's defaults; the lease overridden.
fdds::DomainParticipantQos churn_qos(int lease_ms) {
  fdds::DomainParticipantQos q = fdds::PARTICIPANT_QOS_DEFAULT;
  auto* f = fdds::DomainParticipantFactory::get_instance();
  if (const char* x = std::getenv("NANOMRAC_DDS_PROFILES"); x != nullptr && *x != '\0') {
    if (f->load_XML_profiles_file(x) != ReturnCode_t::RETCODE_OK ||
        f->get_participant_qos_from_profile("nanomrac_participant_loopback", q) != ReturnCode_t::RETCODE_OK) {
      std::fprintf(stderr, "discovery_churn: no profile nanomrac_participant_loopback in %s\n", x);
      std::exit(2);
    }
  }
  q.wire_protocol().builtin.discovery_config.leaseDuration = {0, static_cast<uint32_t>(lease_ms) * 1000000u};
  q.wire_protocol().builtin.discovery_config.leaseDuration_announcementperiod = {0, 1000000u};
  return q;
}

void churn(int domain, int lease_ms, bool killed, std::chrono::steady_clock::time_point until, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> life_ms(1, 60);
  while (std::chrono::steady_clock::now() < until) {
    if (killed) {
      const pid_t c = fork();
      if (c == 0) {
        fdds::DomainParticipantFactory::get_instance()->create_participant(domain, churn_qos(lease_ms));
        std::this_thread::sleep_for(std::chrono::milliseconds(life_ms(rng)));  // the experiment: a participant's life
        raise(SIGKILL);
      }
      if (c > 0) waitpid(c, nullptr, 0);
      continue;
    }
    auto* f = fdds::DomainParticipantFactory::get_instance();
    auto* p = f->create_participant(domain, churn_qos(lease_ms));
    std::this_thread::sleep_for(std::chrono::milliseconds(life_ms(rng)));  // the experiment: a participant's life
    if (p != nullptr) f->delete_participant(p);
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: discovery_churn DOMAIN SECONDS [PROCS=4] [LEASE_MS=5]\n");
    return 2;
  }
  const int domain = std::atoi(argv[1]);
  const int seconds = std::atoi(argv[2]);
  const int procs = argc > 3 ? std::atoi(argv[3]) : 4;
  const int lease_ms = argc > 4 ? std::atoi(argv[4]) : 5;
  if (domain < 0 || domain > 232 || seconds < 1 || procs < 1 || lease_ms < 1 || lease_ms > 999) {
    std::fprintf(stderr, "discovery_churn: DOMAIN in [0, 232], SECONDS >= 1, PROCS >= 1, LEASE_MS in [1, 999]\n");
    return 2;
  }
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
  std::vector<pid_t> workers;
  for (int i = 0; i < procs; ++i) {
    const pid_t c = fork();
    if (c == 0) {
      churn(domain, lease_ms, i % 3 == 2, until, 1234u + static_cast<unsigned>(i));
      _exit(0);
    }
    workers.push_back(c);
  }
  for (pid_t w : workers) waitpid(w, nullptr, 0);
  return 0;
}
