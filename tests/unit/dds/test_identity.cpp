// Who may publish and read what (common/dds/topics.def) against the permissions that
// deploy/make_dds_pki.sh grants, and the exactly-once cache keyed by the sender
// (services/common/request_log.hpp).
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "dds/identity.hpp"
#include "dds/topics.hpp"
#include "managed_node.hpp"
#include "request_log.hpp"

namespace nd = nanomrac::dds;
namespace msg = nanomrac::msg;

namespace {
std::set<std::string> words(const std::string& s) {
  std::istringstream in(s);
  std::set<std::string> out;
  for (std::string w; in >> w;) out.insert(w);
  return out;
}
// The topics (nanomrac/ stripped) of one section (publish | subscribe) of a permissions
// document that deploy/make_dds_pki.sh wrote (the suite's PKI, made at build time).
std::set<std::string> granted(const std::string& identity, const std::string& section) {
  std::ifstream in(std::string(NANOMRAC_TEST_PKI) + "/" + identity + "/permissions.xml");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  std::set<std::string> out;
  const auto from = text.find("<" + section + ">");
  if (from == std::string::npos) return out;
  const auto to = text.find("</" + section + ">", from);
  const std::string part = text.substr(from, to - from);
  const std::regex re(R"re(<topic>nanomrac/([^<]+)</topic>)re");
  for (auto it = std::sregex_iterator(part.begin(), part.end(), re); it != std::sregex_iterator(); ++it)
    out.insert((*it)[1]);
  return out;
}
}  // namespace

// The permissions documents grant exactly what the registry (common/dds/topics.def) says:
// each identity publishes its topics and subscribes to its topics (every topic when it reads
// all) — the script's parse of the registry checked against the compiler's.
TEST(Identity, ThePermissionsGrantExactlyWhatTheTopicRegistrySays) {
  std::map<std::string, bool> reads_all;
#define NANOMRAC_IDENTITY(name, all) reads_all[#name] = all;
#define NANOMRAC_TOPIC(...)
#include "dds/topics.def"
#undef NANOMRAC_TOPIC
#undef NANOMRAC_IDENTITY
  ASSERT_EQ(reads_all.size(), std::size(nd::kIdentities));
  std::map<std::string, std::set<std::string>> pub, sub;  // identity -> topics, from the registry
  for (const auto& t : nd::topics::kAll) {
    const std::string name = std::string(t.name).substr(9);  // "nanomrac/"
    for (const auto& id : words(t.publishers)) pub[id].insert(name);
    for (const auto& id : words(t.subscribers)) sub[id].insert(name);
    for (const auto& [id, all] : reads_all)
      if (all) sub[id].insert(name);
  }
  for (const char* id : nd::kIdentities) {
    EXPECT_EQ(granted(id, "publish"), pub[id]) << "identity '" << id << "': what it may publish";
    EXPECT_EQ(granted(id, "subscribe"), sub[id]) << "identity '" << id << "': what it may read";
    EXPECT_FALSE(granted(id, "subscribe").empty()) << id;
  }
  EXPECT_TRUE(granted("shell", "publish").empty()) << "the lab shell sends nothing";
  EXPECT_EQ(sub["shell"].count("command"), 0u);
}

TEST(Identity, PrefixesAreDistinctAndAdjustedAndNameTheirIdentity) {
  std::set<std::string> seen;
  for (const char* id : nd::kIdentities) {
    const auto p6 = nd::identity_prefix(id);
    EXPECT_EQ(p6[0] & 0x80, 0x80) << id;
    EXPECT_TRUE(seen.insert(std::string(p6.begin(), p6.end())).second) << id;
    nd::GuidPrefix g{};
    std::copy(p6.begin(), p6.end(), g.begin());
    g[5] |= 1;  // bit 47 is the candidate key's: not part of the identity
    g[11] = 0x42;
    EXPECT_EQ(nd::identity_of(g), id);
    g[2] ^= 0x10;
    EXPECT_EQ(nd::identity_of(g), "") << id << " with a changed hash bit";
  }
  nd::GuidPrefix unsecured{0x01, 0x0f, 0x12, 0x34};  // Fast DDS's vendor prefix: no adjusted key
  EXPECT_EQ(nd::identity_of(unsecured), "");
}

TEST(Identity, ClaimsMustBeTheWritersOwn) {
  msg::CommandReply r;
  r.responder("mrac-loop");
  EXPECT_TRUE(nd::claims_consistent(r, "loop"));
  EXPECT_FALSE(nd::claims_consistent(r, "plant"));
  msg::NodeStatus s;
  s.node("mrac-estimator");
  EXPECT_TRUE(nd::claims_consistent(s, "estimator"));
  EXPECT_FALSE(nd::claims_consistent(s, "plant"));
  EXPECT_TRUE(nd::listed("estimator plant", "plant"));
  EXPECT_FALSE(nd::listed("estimator plant", "plan"));
  EXPECT_FALSE(nd::listed("estimator plant", ""));
}

// A command's issuer "NAME@<participant>" (CommandClient) is taken only from that participant.
TEST(Identity, ACommandsIssuerNamesItsWritersParticipant) {
  const std::string me = "0123456789abcdef01234567", other = "0123456789abcdef01234568";
  EXPECT_EQ(nd::issuer_participant("test-42@" + me), me);
  EXPECT_EQ(nd::issuer_participant("a@b@" + me), me);  // the last '@'
  EXPECT_EQ(nd::issuer_participant("mrac-ctl"), "");
  EXPECT_EQ(nd::issuer_participant("x@0123"), "");                        // not 24 digits
  EXPECT_EQ(nd::issuer_participant("x@0123456789ABCDEF01234567"), "");  // not lower-case hex
  msg::Command c;
  c.issuer("test-42@" + me);
  EXPECT_TRUE(nd::issuer_consistent(c, nd::Sender{me, "test"}));
  EXPECT_FALSE(nd::issuer_consistent(c, nd::Sender{other, "launcher"}));
  c.issuer("a hand-made command");  // names no participant: as before
  EXPECT_TRUE(nd::issuer_consistent(c, nd::Sender{other, "launcher"}));
}

TEST(RequestLog, KeyedByTheSenderAndAnAbortIsAlwaysExecuted) {
  nanomrac::services::RequestLog log;
  int executed = 0;
  auto exec = [&](const msg::Command&) {
    ++executed;
    msg::CommandReply r;
    r.accepted(true);
    r.reason("done " + std::to_string(executed));
    return r;
  };
  auto stamp = [](msg::CommandReply&) {};
  msg::Command c;
  c.request_id(7);
  c.issuer("gateway");
  c.kind(msg::CMD_STOP_RUN);
  const auto a = log.answer(c, "mallory", true, "mrac-loop", exec, stamp);
  const auto b = log.answer(c, "gateway-identity", true, "mrac-loop", exec, stamp);  // same issuer and id
  EXPECT_EQ(executed, 2) << "another sender's request with the same id was answered from the cache";
  const auto b2 = log.answer(c, "gateway-identity", true, "mrac-loop", exec, stamp);
  EXPECT_EQ(executed, 2) << "a repeat of the same sender's request was executed again";
  EXPECT_EQ(b2->reason(), b->reason());
  EXPECT_NE(a->reason(), b->reason());
  c.kind(msg::CMD_ABORT);
  c.request_id(8);
  (void)log.answer(c, "gateway-identity", true, "mrac-loop", exec, stamp);
  (void)log.answer(c, "gateway-identity", true, "mrac-loop", exec, stamp);
  EXPECT_EQ(executed, 4) << "an abort was answered from the cache";
  c.request_id(0);
  c.kind(msg::CMD_STOP_RUN);
  EXPECT_FALSE(log.answer(c, "gateway-identity", true, "mrac-loop", exec, stamp)->accepted());
  EXPECT_FALSE(log.answer(c, "x", false, "mrac-loop", exec, stamp).has_value());
}

namespace {
// A managed node that counts what it publishes (managed_node.hpp).
struct ProbeNode : nanomrac::services::ManagedNode {
  ProbeNode() : ManagedNode("probe", msg::STATE_UNCONFIGURED, "new", std::chrono::hours(1)) {}
  int published = 0;
  void publish_status() override {
    ++published;
    status_sent();
  }
  using ManagedNode::answer;
  using ManagedNode::set_state;
  using ManagedNode::set_status_period;
  using ManagedNode::status_due;
  using ManagedNode::config_id_;
  using ManagedNode::run_id_;
};
}  // namespace

TEST(ManagedNode, EachChangeIsPublishedAndNothingLeavesFinalized) {
  ProbeNode n;
  EXPECT_EQ(n.state(), msg::STATE_UNCONFIGURED);
  n.set_state(msg::STATE_INACTIVE, "configured");
  n.set_state(msg::STATE_ACTIVE, "run 1");
  EXPECT_EQ(n.published, 2) << "a change of state was not published at once";
  EXPECT_EQ(n.state(), msg::STATE_ACTIVE);
  EXPECT_EQ(n.reason(), "run 1");
  EXPECT_FALSE(n.status_due()) << "just published, with a period of an hour";
  n.set_status_period(std::chrono::milliseconds(0));
  n.publish_status();
  EXPECT_TRUE(n.status_due());
  n.set_state(msg::STATE_FINALIZED, "shut down");
  const int before = n.published;
  n.set_state(msg::STATE_INACTIVE, "a late callback");
  EXPECT_EQ(n.state(), msg::STATE_FINALIZED) << "a finalized node changed state";
  EXPECT_EQ(n.reason(), "shut down");
  EXPECT_EQ(n.published, before);
  EXPECT_FALSE(nanomrac::services::ManagedNode::allowed(msg::STATE_FINALIZED, msg::STATE_ACTIVE));
  EXPECT_TRUE(nanomrac::services::ManagedNode::allowed(msg::STATE_FAULT, msg::STATE_INACTIVE));
}

TEST(ManagedNode, RepliesCarryTheNodesStateRunAndConfigurationAndAreGivenOnce) {
  ProbeNode n;
  n.set_state(msg::STATE_INACTIVE, "configured");
  n.run_id_ = 41;
  n.config_id_ = 3;
  int executed = 0;
  auto exec = [&](const msg::Command&) {
    ++executed;
    msg::CommandReply r;
    r.accepted(true);
    r.reason("ok");
    return r;
  };
  msg::Command c;
  c.request_id(5);
  c.issuer("gateway");
  c.kind(msg::CMD_STOP_RUN);
  const auto r = n.answer(c, "gateway-key", true, exec);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->state(), msg::STATE_INACTIVE);
  EXPECT_EQ(r->run_id(), 41u);
  EXPECT_EQ(r->config_id(), 3u);
  EXPECT_EQ(r->responder().to_string(), "probe");
  (void)n.answer(c, "gateway-key", true, exec);
  EXPECT_EQ(executed, 1) << "a repeated request was executed again";
  EXPECT_FALSE(n.answer(c, "gateway-key", false, exec).has_value()) << "answered a command that is not its own";
}
