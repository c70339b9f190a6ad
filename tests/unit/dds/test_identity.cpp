// Who may publish what (common/dds/topics.hpp, identity.hpp) against the permissions that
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
// PUB[name]="a b c" of the script: name -> topics.
std::map<std::string, std::set<std::string>> script_publishers() {
  std::ifstream in(NANOMRAC_SOURCE_DIR "/deploy/make_dds_pki.sh");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  std::map<std::string, std::set<std::string>> out;
  const std::regex re(R"re(PUB\[([a-z]+)\]="([^"]*)")re");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), re); it != std::sregex_iterator(); ++it)
    out[(*it)[1]] = words((*it)[2]);
  return out;
}
}  // namespace

TEST(Identity, TheTopicTableAndThePermissionsGrantTheSamePublishers) {
  const auto script = script_publishers();
  ASSERT_FALSE(script.empty()) << "no PUB[...] table in deploy/make_dds_pki.sh";
  std::map<std::string, std::set<std::string>> table;  // identity -> topics, from topics.hpp
  for (const auto& t : nd::topics::kAll)
    for (const auto& id : words(t.publishers)) table[id].insert(std::string(t.name).substr(9));  // "nanomrac/"
  for (const char* id : nd::kIdentities) {
    const auto s = script.count(id) ? script.at(id) : std::set<std::string>{};
    const auto c = table.count(id) ? table.at(id) : std::set<std::string>{};
    EXPECT_EQ(s, c) << "identity '" << id << "': make_dds_pki.sh and topics.hpp disagree";
  }
  for (const auto& [id, topics] : script)
    EXPECT_TRUE(words("loop estimator plant gateway recorder launcher shell test").count(id)) << id;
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
