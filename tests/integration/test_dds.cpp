// Real Fast DDS on loopback, private domain per test process.
#include <chrono>
#include <thread>
#include <unistd.h>

#include <gtest/gtest.h>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"

namespace nd = nanomrac::dds;
namespace msg = nanomrac::msg;
using namespace std::chrono_literals;

namespace {
int private_domain() { return 100 + static_cast<int>(::getpid() % 100); }
}  // namespace

TEST(Dds, SampleBlockRoundTripOnLoopback) {
  nd::Participant a(private_domain(), "test-writer"), b(private_domain(), "test-reader");
  nd::Writer<msg::SampleBlock, msg::SampleBlockPubSubType> w(a, "nanomrac/samples", "samples_writer");
  nd::Reader<msg::SampleBlock, msg::SampleBlockPubSubType> r(b, "nanomrac/samples", "samples_reader");
  ASSERT_TRUE(w.wait_matched(1, 5000ms));
  for (std::uint64_t blk = 0; blk < 10; ++blk) {
    msg::SampleBlock s;
    s.first_k(blk * msg::kBlockSamples);
    s.count(msg::kBlockSamples);
    for (std::uint32_t i = 0; i < msg::kBlockSamples; ++i) s.y()[i] = static_cast<double>(blk * 1000 + i);
    ASSERT_TRUE(w.write(s));
  }
  msg::SampleBlock got;
  for (std::uint64_t blk = 0; blk < 10; ++blk) {
    ASSERT_TRUE(r.take(got, 2s)) << blk;
    EXPECT_EQ(got.first_k(), blk * msg::kBlockSamples);  // reliable, in order, nothing lost
    EXPECT_EQ(got.y()[199], static_cast<double>(blk * 1000 + 199));
  }
}

TEST(Dds, LateJoinerGetsTheLastThetaC) {
  nd::Participant a(private_domain(), "test-estimator");
  nd::Writer<msg::ControllerParams, msg::ControllerParamsPubSubType> w(a, "nanomrac/theta_c", "state_writer");
  EXPECT_EQ(w.get()->get_qos().durability().kind, eprosima::fastdds::dds::TRANSIENT_LOCAL_DURABILITY_QOS);
  for (std::uint64_t s = 1; s <= 3; ++s) {
    msg::ControllerParams p;
    p.sequence_number(s);
    p.c0(41133.9 * s);
    ASSERT_TRUE(w.write(p));
  }
  // The reader joins after the writes: TRANSIENT_LOCAL, depth 1 gives it the last one.
  nd::Participant b(private_domain(), "test-loop");
  nd::Reader<msg::ControllerParams, msg::ControllerParamsPubSubType> r(b, "nanomrac/theta_c", "state_reader");
  msg::ControllerParams got;
  ASSERT_TRUE(r.take(got, 5s));
  EXPECT_EQ(got.sequence_number(), 3u);
  EXPECT_DOUBLE_EQ(got.c0(), 3 * 41133.9);
  EXPECT_FALSE(r.take(got));
}

TEST(Dds, DomainIdAndProfileErrorsAreNamed) {
  EXPECT_EQ(nd::domain_id(7), 7);
  EXPECT_THROW(nd::domain_id(233), std::invalid_argument);
  ::setenv("NANOMRAC_DOMAIN", "12", 1);
  EXPECT_EQ(nd::domain_id(), 12);
  ::setenv("NANOMRAC_DOMAIN", "twelve", 1);
  EXPECT_THROW(nd::domain_id(), std::invalid_argument);
  ::unsetenv("NANOMRAC_DOMAIN");
  try {
    nd::load_profiles("/nonexistent/profiles.xml");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/profiles.xml"), std::string::npos);
  }
  nd::Participant a(private_domain(), "test-bad-profile");
  EXPECT_THROW((nd::Writer<msg::Estimates, msg::EstimatesPubSubType>(a, "nanomrac/estimates", "no_such_profile")),
               std::runtime_error);
}
