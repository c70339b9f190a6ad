// The health file (common/health/health_file.hpp): the line's format, the writer's
// cadence and atomic replacement, and the verdicts a healthcheck gets.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "health/health_file.hpp"

namespace h = nanomrac::health;
using namespace std::chrono_literals;

namespace {
std::string temp_path(const char* name) {
  return (std::filesystem::temp_directory_path() / (std::string(name) + "-" + std::to_string(::getpid()))).string();
}
std::string slurp(const std::string& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), {}};
}
void write(const std::string& p, const std::string& s) { std::ofstream(p) << s; }
}  // namespace

TEST(Health, LineRoundTripsAndReasonsBecomeOneLine) {
  const h::Entry e{"mrac-loop", "active", "run 7 started\n(payload-step)", 1797179521409, 4242};
  const std::string line = h::format(e);
  EXPECT_EQ(line, "nanomrac-health 1 mrac-loop active 1797179521409 4242 run 7 started (payload-step)");
  const auto back = h::parse(line);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->service, "mrac-loop");
  EXPECT_EQ(back->state, "active");
  EXPECT_EQ(back->unix_ms, 1797179521409);
  EXPECT_EQ(back->pid, 4242);
  EXPECT_EQ(back->reason, "run 7 started (payload-step)");
  std::string why;
  EXPECT_FALSE(h::parse("hello 1 a b 1 2 r", &why));
  EXPECT_NE(why.find("not a nanomrac health line"), std::string::npos) << why;
  EXPECT_FALSE(h::parse("nanomrac-health 2 a b 1 2 r", &why));
  EXPECT_NE(why.find("version 2"), std::string::npos) << why;
  EXPECT_FALSE(h::parse("nanomrac-health 1 mrac-loop active", &why));
  EXPECT_NE(why.find("truncated"), std::string::npos) << why;
}

TEST(Health, WriterRewritesOnChangeAndWhenDueAndRemovesAtExit) {
  const std::string p = temp_path("nanomrac-health-writer");
  {
    h::Writer w(p, "mrac-plant");
    w.update("inactive", "configuration 1 seen", 200ms);
    const auto first = h::parse(slurp(p).substr(0, slurp(p).find('\n')));
    ASSERT_TRUE(first);
    EXPECT_EQ(first->state, "inactive");
    EXPECT_EQ(first->pid, ::getpid());
    EXPECT_FALSE(std::filesystem::exists(p + ".tmp"));
    // Not due, unchanged: the file keeps its time stamp.
    std::this_thread::sleep_for(20ms);  // the experiment: time passes, within the 200 ms period
    w.update("inactive", "configuration 1 seen", 200ms);
    EXPECT_EQ(h::parse(slurp(p).substr(0, slurp(p).find('\n')))->unix_ms, first->unix_ms);
    // A change is written at once.
    w.update("active", "run 3", 200ms);
    EXPECT_EQ(h::parse(slurp(p).substr(0, slurp(p).find('\n')))->state, "active");
    // Unchanged but due: rewritten with a newer time.
    const auto before = h::parse(slurp(p).substr(0, slurp(p).find('\n')))->unix_ms;
    std::this_thread::sleep_for(250ms);  // the experiment: the 200 ms period passes
    w.update("active", "run 3", 200ms);
    EXPECT_GT(h::parse(slurp(p).substr(0, slurp(p).find('\n')))->unix_ms, before);
    w.remove();
    EXPECT_FALSE(std::filesystem::exists(p));
  }
  h::Writer none("", "mrac-plant");  // no --health-file: nothing written, no error
  none.update("inactive", "x");
  none.remove();
}

TEST(Health, VerdictsNameWhatIsWrong) {
  const std::string p = temp_path("nanomrac-health-check");
  const std::int64_t now = 1797179521409;
  auto line = [&](const char* state, std::int64_t t) {
    write(p, h::format({"mrac-loop", state, "why not", t, 77}) + "\n");
  };
  line("inactive", now - 400);
  auto v = h::check(p, 5000ms, now);
  EXPECT_TRUE(v.healthy) << v.message;
  EXPECT_NE(v.message.find("mrac-loop inactive (why not), pid 77, written 0.4 s ago"), std::string::npos) << v.message;
  line("active", now - 6000);
  v = h::check(p, 5000ms, now);
  EXPECT_FALSE(v.healthy);
  EXPECT_NE(v.message.find("stale, older than 5.0 s"), std::string::npos) << v.message;
  line("fault", now);
  v = h::check(p, 5000ms, now);
  EXPECT_FALSE(v.healthy);
  EXPECT_NE(v.message.find("mrac-loop fault"), std::string::npos) << v.message;
  line("finalized", now);
  EXPECT_FALSE(h::check(p, 5000ms, now).healthy);
  write(p, "garbage\n");
  v = h::check(p, 5000ms, now);
  EXPECT_FALSE(v.healthy);
  EXPECT_NE(v.message.find(p), std::string::npos) << v.message;
  std::remove(p.c_str());
  v = h::check(p, 5000ms, now);
  EXPECT_FALSE(v.healthy);
  EXPECT_NE(v.message.find("no health file " + p), std::string::npos) << v.message;
}
