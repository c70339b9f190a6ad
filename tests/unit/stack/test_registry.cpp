// The machine's registry of DDS domain ids (common/stack/registry.hpp): leases are
// exclusive across threads of one process and across processes, end with their holder
// however it ends, and `mrac stack domain` holds one for a program in another language.
#include <csignal>
#include <cstdlib>
#include <set>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include "stack/registry.hpp"

namespace ns = nanomrac::stack;

namespace {
// Every test on a lock directory of its own: the machine's real leases are not touched.
class Registry : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = ::testing::TempDir() + "nanomrac_registry_" + std::to_string(::getpid()) + "_" +
           ::testing::UnitTest::GetInstance()->current_test_info()->name();
    ::setenv("NANOMRAC_LOCK_DIR", dir_.c_str(), 1);
  }
  void TearDown() override {
    ::unsetenv("NANOMRAC_LOCK_DIR");
    std::system(("rm -rf '" + dir_ + "'").c_str());
  }
  std::string dir_;
};

// Waits for a child to exit; its exit code (-1: signalled).
int reap(pid_t pid) {
  int st = 0;
  ::waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}
}  // namespace

TEST_F(Registry, LeasesAreExclusiveAndEndWithTheirObject) {
  std::set<int> ids;
  {
    auto a = ns::DomainLease::acquire(10, 12);
    auto b = ns::DomainLease::acquire(10, 12);
    auto c = ns::DomainLease::acquire(10, 12);
    ids = {a.domain(), b.domain(), c.domain()};
    EXPECT_EQ(ids, (std::set<int>{10, 11, 12}));
    for (int d : ids) EXPECT_TRUE(ns::DomainLease::held(d)) << d;
    try {
      (void)ns::DomainLease::acquire(10, 12);
      ADD_FAILURE() << "a fourth lease of three ids";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("[10, 12]"), std::string::npos) << e.what();
    }
    auto moved = std::move(b);  // the lease moves, it is not released
    EXPECT_TRUE(ns::DomainLease::held(moved.domain()));
  }
  for (int d : ids) EXPECT_FALSE(ns::DomainLease::held(d)) << d;
  EXPECT_THROW((void)ns::DomainLease::acquire(0, 5), std::invalid_argument);
  EXPECT_THROW((void)ns::DomainLease::acquire(5, 233), std::invalid_argument);
}

TEST_F(Registry, AnotherProcessesLeaseIsRespectedAndEndsWhenItIsKilled) {
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    auto l = ns::DomainLease::acquire(20, 20);
    const char ok = 1;
    (void)!::write(ready[1], &ok, 1);
    for (;;) ::pause();
  }
  ::close(ready[1]);
  char ok = 0;
  ASSERT_EQ(::read(ready[0], &ok, 1), 1) << "the child did not lease domain 20";
  ::close(ready[0]);
  EXPECT_TRUE(ns::DomainLease::held(20));
  EXPECT_THROW((void)ns::DomainLease::acquire(20, 20), std::runtime_error);
  ::kill(child, SIGKILL);  // no clean-up of its own: the kernel frees the lock
  reap(child);
  EXPECT_FALSE(ns::DomainLease::held(20));
  EXPECT_EQ(ns::DomainLease::acquire(20, 20).domain(), 20);
}

TEST_F(Registry, MracStackDomainHoldsALeaseUntilItsStdinCloses) {
  int in[2], out[2];
  ASSERT_EQ(::pipe(in), 0);
  ASSERT_EQ(::pipe(out), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::dup2(in[0], 0);
    ::dup2(out[1], 1);
    ::close(in[1]);
    ::close(out[0]);
    ::execl(NANOMRAC_BIN_DIR "/mrac", "mrac", "stack", "domain", "--first", "30", "--last", "31", nullptr);
    ::_exit(127);
  }
  ::close(in[0]);
  ::close(out[1]);
  std::string line;
  char ch = 0;
  while (::read(out[0], &ch, 1) == 1 && ch != '\n') line += ch;
  ASSERT_FALSE(line.empty()) << "mrac stack domain printed nothing";
  const int d = std::stoi(line);
  EXPECT_TRUE(d == 30 || d == 31) << line;
  EXPECT_TRUE(ns::DomainLease::held(d));
  ::close(in[1]);  // the holder is done
  EXPECT_EQ(reap(child), 0);
  ::close(out[0]);
  EXPECT_FALSE(ns::DomainLease::held(d));
  // `held` answers for the CLI too, and a bad id is named.
  EXPECT_EQ(std::system(NANOMRAC_BIN_DIR "/mrac stack held 30"), 1 << 8);  // free: exit 1
  EXPECT_EQ(std::system(NANOMRAC_BIN_DIR "/mrac stack held 999 2>/dev/null"), 2 << 8);
}
