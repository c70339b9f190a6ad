#include "estimation/replay.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>

namespace nanomrac::estimation {

namespace {
bool same_theta(const RecordedTheta& r, std::uint64_t valid_from, const control::ThetaC& th) {
  bool same = r.valid_from == valid_from && r.theta.theta3 == th.theta3 && r.theta.c0 == th.c0;
  for (int q = 0; q < control::kThetaSize; ++q)
    same = same && r.theta.theta1[q] == th.theta1[q] && r.theta.theta2[q] == th.theta2[q];
  return same;
}
}  // namespace

ReplayResult replay(const ReplayInput& in, const EstimatorConfig& cfg, const control::PlantParameters& p0, bool adapt,
                    std::uint64_t map_every, std::uint64_t theta_delay) {
  RunEstimator re(cfg, p0, adapt, map_every, theta_delay);
  std::map<std::uint64_t, const RecordedEstimate*> at_k;
  for (const auto& e : in.estimates) at_k[e.k] = &e;
  std::map<std::uint64_t, const RecordedTheta*> at_seq;
  for (const auto& t : in.theta) at_seq[t.sequence] = &t;
  ReplayResult res;
  const std::size_t n = std::min(in.u->size(), in.y->size());
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint64_t k = in.first_k + i;
    const auto s = re.sample(k, (*in.u)[i], (*in.y)[i]);
    if (!s.publish) continue;
    const auto it = at_k.find(k);
    const RecordedEstimate* r = it == at_k.end() ? nullptr : it->second;
    res.slots.push_back({k, s.p, r});
    if (r) {
      ++res.matched;
      const double rv[3] = {r->p.b0, r->p.a1, r->p.a0}, pv[3] = {s.p.b0, s.p.a1, s.p.a0};
      bool same = true;
      for (int q = 0; q < 3; ++q) {
        same = same && std::memcmp(&rv[q], &pv[q], sizeof(double)) == 0;
        if (rv[q] != 0) res.max_rel[q] = std::max(res.max_rel[q], std::abs(pv[q] - rv[q]) / std::abs(rv[q]));
      }
      res.identical += same;
    }
    if (const auto t = at_seq.find(re.sequence(k)); t != at_seq.end()) {
      ++res.theta_matched;
      res.theta_identical += same_theta(*t->second, re.valid_from(k), re.estimator().theta_c());
    }
  }
  res.final_estimate = re.estimator().estimate();
  res.restarts = re.restarts();
  res.all_identical = res.matched == in.estimates.size() && res.identical == res.matched &&
                      res.theta_matched == in.theta.size() && res.theta_identical == res.theta_matched;
  return res;
}

}  // namespace nanomrac::estimation
