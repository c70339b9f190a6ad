// The parts of `mrac` whose input needs a running stack, tested without one: the text
// views and exit codes of `mrac lab` on messages built here.
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "lab_command.hpp"
#include "nanomrac/lab/v1/lab.pb.h"

namespace v1 = nanomrac::lab::v1;

namespace {
v1::ValidateConfigResponse validation(bool satisfied) {
  v1::ValidateConfigResponse r;
  auto* d = r.mutable_design();
  d->set_stable(true);
  d->set_s_bandwidth_hz(91.8);
  d->mutable_robustness()->set_margin(satisfied ? 0.9 : 1.28833);
  d->mutable_robustness()->set_satisfied(satisfied);
  return r;
}
}  // namespace

// A file whose design fails eq. (10) is valid but not fit to run: exit 6, not 0 (and not
// 2, which says the file itself is wrong).
TEST(MracLabUnits, ValidateExitsSixWhenEq10IsNotSatisfied) {
  std::ostringstream out;
  const auto bad = validation(false);
  nanomrac::cli::print_validation(out, "stage.yaml", bad);
  EXPECT_NE(out.str().find("NOT satisfied"), std::string::npos) << out.str();
  EXPECT_EQ(nanomrac::cli::validation_exit_code(bad), 6);
  EXPECT_EQ(nanomrac::cli::validation_exit_code(validation(true)), 0);
}

// The gateway sends 0, 0, 0 when the run has no estimate yet: say so, not "b0 0".
TEST(MracLabUnits, StatusWithoutAnEstimateSaysSo) {
  v1::StageStatus s;
  std::ostringstream none;
  nanomrac::cli::print_status(none, s);
  EXPECT_NE(none.str().find("estimate none yet"), std::string::npos) << none.str();
  EXPECT_EQ(none.str().find("b0 0,"), std::string::npos) << none.str();
  s.set_b0(2.1e6);
  s.set_a1(120);
  s.set_a0(2e7);
  std::ostringstream some;
  nanomrac::cli::print_status(some, s);
  EXPECT_NE(some.str().find("estimate b0 2.1e+06, a1 120, a0 2e+07"), std::string::npos) << some.str();
}
