// DDS Security's access control on one identity's participant (common/dds/security.hpp,
// deploy/make_dds_pki.sh): each identity may create exactly the writers and readers its
// permissions document grants. The PKI is made by the script into a temporary directory
// (NANOMRAC_SOURCE_DIR), once per test process.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "dds/dds.hpp"
#include "dds/security.hpp"
#include "dds/topics.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "support/domain.hpp"

namespace d = nanomrac::dds;
namespace msg = nanomrac::msg;

namespace {
// The suite's PKI, made at build time (tests/CMakeLists.txt; deploy/make_dds_pki.sh).
std::string pki() { return NANOMRAC_TEST_PKI; }
int domain() { return nanomrac::testing::leased_domain(); }  // the machine's registry
}  // namespace

TEST(Security, TheRecordersIdentityReadsThetaCButCannotPublishIt) {
  d::set_security(d::security_from_dir(pki(), "recorder"));
  d::Participant part(domain(), "security-test-recorder");
  EXPECT_NO_THROW((d::Reader<msg::ControllerParams>(part, d::topics::kThetaC)));
  try {
    d::Writer<msg::ControllerParams> w(part, d::topics::kThetaC);
    FAIL() << "the recorder's identity created a theta_c writer";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot create a writer on 'nanomrac/theta_c'"), std::string::npos) << e.what();
  }
  EXPECT_THROW((d::Writer<msg::Command>(part, d::topics::kCommand)), std::runtime_error);
  EXPECT_NO_THROW((d::Writer<msg::RecorderStatus>(part, d::topics::kRecorderStatus)));
}

TEST(Security, OnlyTheEstimatorPublishesThetaCAndOnlyTheLoopSamples) {
  d::set_security(d::security_from_dir(pki(), "estimator"));
  d::Participant part(domain(), "security-test-estimator");
  EXPECT_NO_THROW((d::Writer<msg::ControllerParams>(part, d::topics::kThetaC)));
  EXPECT_THROW((d::Writer<msg::SampleBlock>(part, d::topics::kSamples)), std::runtime_error);
  EXPECT_THROW((d::Writer<msg::DaqSample>(part, d::topics::kDaqSample)), std::runtime_error);
  EXPECT_THROW((d::Reader<msg::DaqCommand>(part, d::topics::kDaqCommand)), std::runtime_error);
}

TEST(Security, TheGatewayCommandsButMovesNoStageDirectly) {
  d::set_security(d::security_from_dir(pki(), "gateway"));
  d::Participant part(domain(), "security-test-gateway");
  EXPECT_NO_THROW((d::Writer<msg::Command>(part, d::topics::kCommand)));
  EXPECT_THROW((d::Writer<msg::ControllerParams>(part, d::topics::kThetaC)), std::runtime_error);
  EXPECT_THROW((d::Writer<msg::DaqCommand>(part, d::topics::kDaqCommand)), std::runtime_error);
  EXPECT_THROW((d::Writer<msg::Configuration>(part, d::topics::kConfig)), std::runtime_error);
}

TEST(Security, ChecksNameTheBadFile) {
  auto f = d::security_from_dir(pki(), "loop");
  EXPECT_NO_THROW(d::check_security(f));
  f.private_key = d::security_from_dir(pki(), "plant").private_key;
  try {
    d::check_security(f);
    FAIL() << "another identity's key was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("does not belong to certificate"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)d::parse_security("no-colon"), std::invalid_argument);
  f = d::security_from_dir(pki(), "nobody");
  try {
    d::check_security(f);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("nobody/cert.pem' is missing"), std::string::npos) << e.what();
  }
}

// Fast DDS 2.9 cannot authenticate through a discovery server (secured clients find no
// one: seen here with fast-discovery-server under its own identity), so the pair is
// refused at the first participant, by name, not left to fail silently.
TEST(Security, NotThroughADiscoveryServer) {
  d::set_security(d::security_from_dir(pki(), "loop"));
  d::set_discovery_servers("127.0.0.1:11811");
  try {
    d::Participant part(domain(), "security-test-ds");
    ADD_FAILURE() << "a secured participant was made as a client of a discovery server";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("cannot authenticate through a discovery server"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:11811"), std::string::npos) << e.what();
  }
  d::set_discovery_servers("");
}
