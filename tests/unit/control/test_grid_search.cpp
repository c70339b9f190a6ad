#include <gtest/gtest.h>

#include "control/grid_search.hpp"

namespace nc = nanomrac::control;

TEST(GridSearch, TableTwoIsFeasible) {
  const nc::GridSpec g;
  const nc::GridCandidate c = nc::evaluate_triple(g, 900.0, 900.0, 1100.0);
  EXPECT_TRUE(c.feasible);
  EXPECT_LT(c.margin, 1.0);
  EXPECT_GT(c.s_bandwidth_hz, 80.0);
}

TEST(GridSearch, HigherBandwidthIsInfeasibleAtTheSameCutoff) {
  const nc::GridSpec g;
  EXPECT_FALSE(nc::evaluate_triple(g, 1200.0, 1200.0, 1100.0).feasible);
}

TEST(GridSearch, ChoosesTheHighestFeasibleBandwidthAndBestCutoff) {
  nc::GridSpec g;
  g.fm = {700.0, 1100.0, 100.0};
  g.fc = {900.0, 1500.0, 100.0};
  const nc::GridResult r = nc::grid_search(g);
  ASSERT_TRUE(r.best.has_value());
  EXPECT_EQ(r.evaluated, 5u * 7u);
  // Every kept candidate is feasible; the best has the highest worst-case S bandwidth
  // among them and, for its fm, no feasible fc gives a lower worst-case ||S||_inf.
  for (const auto& c : r.per_pair) {
    EXPECT_TRUE(c.feasible);
    EXPECT_LE(c.s_bandwidth_hz, r.best->s_bandwidth_hz + 1e-9);
  }
  for (double fc : g.fc.values()) {
    const nc::GridCandidate c = nc::evaluate_triple(g, r.best->fm_hz, r.best->fm_hz, fc);
    if (c.feasible) {
      EXPECT_GE(c.s_peak, r.best->s_peak - 1e-12) << fc;
    }
  }
  // On this grid that is the paper's Table II.
  EXPECT_DOUBLE_EQ(r.best->fm_hz, 900.0);
  EXPECT_DOUBLE_EQ(r.best->fc_hz, 1100.0);
}

TEST(GridSearch, BadAxisIsRejected) {
  nc::GridSpec g;
  g.fc = {500.0, 30000.0, 100.0};
  EXPECT_THROW(nc::grid_search(g), std::invalid_argument);
  g = {};
  g.fm.step_hz = 0.0;
  EXPECT_THROW(nc::grid_search(g), std::invalid_argument);
}
