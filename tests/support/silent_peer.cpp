// A secured participant that is discovered and then never authenticates: what Fast DDS 2.9's
// "secured pair that never talks" looks like to its peer (docs/security.md), made on purpose.
//   silent_peer DOMAIN NAME WAIT_FOR
// Creates a participant named NAME with the identity of $NANOMRAC_DDS_SECURITY and the
// services' profile, announcing a lease of 10 minutes, and stops itself (SIGSTOP) inside the
// discovery callback of the first participant named WAIT_FOR: that peer has its announcement
// (sent at creation) and a handshake with it is under way, which a stopped process never
// finishes; the long lease keeps the peer from dropping it. Used by
// Recovery.AFollowerRenewsItsParticipantWhenItsLoopNeverAuthenticates; the test SIGKILLs it.
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <string>

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>

#include "dds/dds.hpp"
#include "dds/security.hpp"

namespace fdds = eprosima::fastdds::dds;

namespace {
class StopOnDiscovery final : public fdds::DomainParticipantListener {
 public:
  explicit StopOnDiscovery(std::string name) : name_(std::move(name)) {}
  void on_participant_discovery(fdds::DomainParticipant*,
                                eprosima::fastrtps::rtps::ParticipantDiscoveryInfo&& info) override {
    if (info.status != eprosima::fastrtps::rtps::ParticipantDiscoveryInfo::DISCOVERED_PARTICIPANT) return;
    if (info.info.m_participantName.to_string() != name_) return;
    std::fprintf(stderr, "silent_peer: discovered %s: stopping\n", name_.c_str());
    ::raise(SIGSTOP);
  }

 private:
  std::string name_;
};
}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: silent_peer DOMAIN NAME WAIT_FOR\n");
    return 2;
  }
  const nanomrac::dds::SecurityFiles sec = nanomrac::dds::security();
  if (!sec.enabled()) {
    std::fprintf(stderr, "silent_peer: no $NANOMRAC_DDS_SECURITY: a peer that never authenticates needs one\n");
    return 2;
  }
  nanomrac::dds::load_profiles();
  auto* f = fdds::DomainParticipantFactory::get_instance();
  fdds::DomainParticipantQos q;
  if (f->get_participant_qos_from_profile("nanomrac_participant", q) != ReturnCode_t::RETCODE_OK) {
    std::fprintf(stderr, "silent_peer: no participant profile nanomrac_participant\n");
    return 2;
  }
  q.name(argv[2]);
  q.wire_protocol().builtin.discovery_config.leaseDuration = {600, 0};
  for (const auto& [k, v] : nanomrac::dds::security_properties(sec)) q.properties().properties().emplace_back(k, v);
  StopOnDiscovery listener(argv[3]);
  auto* p = f->create_participant(std::atoi(argv[1]), q, &listener, fdds::StatusMask::none());
  if (p == nullptr) {
    std::fprintf(stderr, "silent_peer: cannot create the participant\n");
    return 1;
  }
  std::fprintf(stderr, "silent_peer: up as %s\n", argv[2]);
  for (;;) ::pause();  // stopped from the callback; SIGKILLed by the test
}
