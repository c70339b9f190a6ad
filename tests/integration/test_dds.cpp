// Real Fast DDS on loopback, private domain per test process.
#include <chrono>
#include <thread>
#include <unistd.h>

#include <gtest/gtest.h>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "support/domain.hpp"
#include "support/wait.hpp"

namespace nd = nanomrac::dds;
namespace msg = nanomrac::msg;
namespace nt = nanomrac::testing;
using namespace std::chrono_literals;

namespace {
int private_domain() { return nanomrac::testing::leased_domain(); }  // the machine's registry
}  // namespace

TEST(Dds, SampleBlockRoundTripOnLoopback) {
  nd::Participant a(private_domain(), "test-writer"), b(private_domain(), "test-reader");
  nd::Writer<msg::SampleBlock> w(a, nd::topics::kSamples);
  nd::Reader<msg::SampleBlock> r(b, nd::topics::kSamples);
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

// MatchedPeers (how the loop knows it has an estimator, LoopStatus.estimator_matched): a
// reader of the samples in one participant and a writer of theta_c in another make both
// counts 1 and still no estimator; a participant with both is one; once it left, none.
TEST(Dds, MatchedPeersNameTheParticipantOnBothEndpointsNotJustCounts) {
  const int d = private_domain();
  nd::Participant loop(d, "test-loop");
  nd::MatchedPeers readers, writers;
  nd::Writer<msg::SampleBlock> samples(loop, nd::topics::kSamples, &readers);
  nd::Reader<msg::ControllerParams> theta(loop, nd::topics::kThetaC, writers);
  nd::Participant a(d, "test-recorder"), b(d, "test-other");
  nd::Reader<msg::SampleBlock> a_reads(a, nd::topics::kSamples);
  nd::Writer<msg::ControllerParams> b_writes(b, nd::topics::kThetaC);
  const auto counts = [&] {
    return "samples matched " + std::to_string(samples.matched()) + ", theta_c matched " + std::to_string(theta.matched()) +
           ", reading participants " + std::to_string(readers.participants().size()) + ", writing participants " +
           std::to_string(writers.participants().size());
  };
  ASSERT_TRUE(nt::eventually("one reader of the samples and one writer of theta_c", 30s,
                             [&] { return samples.matched() == 1 && theta.matched() == 1; }, counts));
  ASSERT_TRUE(nt::eventually("their participants known", 30s,
                             [&] { return readers.participants().size() == 1 && writers.participants().size() == 1; },
                             counts));
  EXPECT_EQ(readers.participants()[0], a.id());
  EXPECT_EQ(writers.participants()[0], b.id());
  EXPECT_FALSE(nd::MatchedPeers::common(readers, writers)) << "a reader here and a writer there are no estimator";
  {
    nd::Participant e(d, "test-estimator");
    nd::Reader<msg::SampleBlock> e_reads(e, nd::topics::kSamples);
    nd::Writer<msg::ControllerParams> e_writes(e, nd::topics::kThetaC);
    EXPECT_TRUE(nt::eventually("a participant both reading the samples and writing theta_c", 30s,
                               [&] { return nd::MatchedPeers::common(readers, writers); }, counts));
  }
  EXPECT_TRUE(nt::eventually("no such participant once the estimator left", 30s,
                             [&] { return !nd::MatchedPeers::common(readers, writers); }, counts));
  EXPECT_EQ(samples.matched(), 1);
  EXPECT_EQ(theta.matched(), 1);
}

TEST(Dds, LateJoinerGetsTheLastState) {
  nd::Participant a(private_domain(), "test-loop");
  nd::Writer<msg::RunInfo> w(a, nd::topics::kRun);
  EXPECT_EQ(w.get()->get_qos().durability().kind, eprosima::fastdds::dds::TRANSIENT_LOCAL_DURABILITY_QOS);
  for (std::uint64_t s = 1; s <= 3; ++s) {
    msg::RunInfo p;
    p.run_id(s);
    ASSERT_TRUE(w.write(p));
  }
  // The reader joins after the writes: TRANSIENT_LOCAL, depth 1 gives it the last one.
  nd::Participant b(private_domain(), "test-estimator");
  nd::Reader<msg::RunInfo> r(b, nd::topics::kRun);
  msg::RunInfo got;
  ASSERT_TRUE(r.take(got, 5s));
  EXPECT_EQ(got.run_id(), 3u);
  EXPECT_FALSE(r.take(got));
}

TEST(Dds, DataTopicsAreVolatileAndCommandsAreNeverReplayed) {
  nd::Participant a(private_domain(), "test-client");
  nd::Writer<msg::Command> w(a, nd::topics::kCommand);
  nd::Writer<msg::ControllerParams> t(a, nd::topics::kThetaC);
  EXPECT_EQ(w.get()->get_qos().durability().kind, eprosima::fastdds::dds::VOLATILE_DURABILITY_QOS);
  EXPECT_EQ(t.get()->get_qos().history().kind, eprosima::fastdds::dds::KEEP_ALL_HISTORY_QOS);
  msg::Command c;
  c.request_id(1);
  ASSERT_TRUE(w.write(c));
  nd::Participant b(private_domain(), "test-late-loop");
  nd::Reader<msg::Command> r(b, nd::topics::kCommand);
  msg::Command got;
  EXPECT_FALSE(r.take(got, 1s));  // a late joiner gets no old command
}

// KEEP_ALL: a reader that stops taking for a while (longer than the writer's history
// holds) loses nothing: its own history absorbs the lag.
TEST(Dds, ALaggingReaderLosesNothing) {
  nd::Participant a(private_domain(), "test-writer"), b(private_domain(), "test-reader");
  nd::Writer<msg::SampleBlock> w(a, nd::topics::kSamples);
  nd::Reader<msg::SampleBlock> r(b, nd::topics::kSamples);
  ASSERT_TRUE(w.wait_matched(1, 5000ms));
  // Both ends matched (each side learns of the other on its own), not a pause.
  ASSERT_TRUE(nt::eventually("the reader matched to the writer", 5s, [&] { return r.matched() >= 1; },
                             [&] { return "matched " + std::to_string(r.matched()); }));
  ASSERT_EQ(r.matched(), 1);
  constexpr std::uint64_t kBlocks = 6000;  // 6 x the writer's history
  std::uint64_t refused = 0;
  std::thread writer([&] {
    msg::SampleBlock s;
    s.count(msg::kBlockSamples);
    for (std::uint64_t blk = 0; blk < kBlocks; ++blk) {
      s.block_seq(blk);
      s.first_k(blk * msg::kBlockSamples);
      ASSERT_TRUE(w.write_blocking(s, [] { return false; }, &refused));
    }
  });
  std::this_thread::sleep_for(1500ms);  // the experiment: the reader lags 1.5 s, not taking, while the writer writes
  msg::SampleBlock got;
  std::uint64_t next = 0;
  while (next < kBlocks && r.take(got, 5s)) {
    ASSERT_EQ(got.block_seq(), next);
    ++next;
  }
  writer.join();
  EXPECT_EQ(next, kBlocks);
  std::printf("6000 blocks through a reader that lagged 1.5 s: all in order, %llu writes retried\n",
              static_cast<unsigned long long>(refused));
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
  EXPECT_THROW((nd::Writer<msg::ControllerParams>(a, "nanomrac/theta_c", "no_such_profile")),
               std::runtime_error);
}

// Discovery servers: the accepted forms and each refusal naming the entry.
TEST(Discovery, ServersParseAndBadOnesAreNamed) {
  namespace nd = nanomrac::dds;
  const auto v = nd::parse_discovery_servers("198.18.0.2:11811,1@198.18.0.3:11900");
  ASSERT_EQ(v.size(), 2u);
  EXPECT_EQ(v[0].id, 0);
  EXPECT_EQ(v[0].ip, "198.18.0.2");
  EXPECT_EQ(v[0].port, 11811);
  EXPECT_EQ(v[1].id, 1);
  EXPECT_EQ(v[1].port, 11900);
  EXPECT_TRUE(nd::parse_discovery_servers("").empty());
  for (const char* bad : {"198.18.0.2", "198.18.0.2:0", "198.18.0.2:70000", "host:11811", "300@198.18.0.2:1",
                          "x@198.18.0.2:1", "198.18.0.2:12a"}) {
    try {
      (void)nd::parse_discovery_servers(bad);
      ADD_FAILURE() << "accepted " << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
    }
  }
}

// A writer or reader of the wrong type for a registry topic is refused at once, naming both
// types (common/dds/topics.def says what each topic carries).
TEST(Dds, AWriterOrReaderOfTheWrongTypeIsRefusedNamingBoth) {
  nd::Participant p(private_domain(), "test-types");
  try {
    nd::Writer<msg::ControllerParams> w(p, nd::topics::kSamples);
    FAIL() << "no throw";
  } catch (const std::logic_error& e) {
    EXPECT_NE(std::string(e.what()).find("'nanomrac/samples' carries SampleBlock, not ControllerParams"),
              std::string::npos)
        << e.what();
  }
  EXPECT_THROW((nd::Reader<msg::Command>(p, nd::topics::kCommandReply)), std::logic_error);
  nd::Writer<msg::SampleBlock> ok(p, nd::topics::kSamples);
  EXPECT_EQ(ok.matched(), 0);
}
