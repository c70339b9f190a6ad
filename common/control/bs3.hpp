#pragma once
// Bogacki–Shampine third-order Runge–Kutta, fixed step (the integrator of the paper's
// Section V-A at fs = 40 kHz):
//   k1 = f(t, x)
//   k2 = f(t + h/2,  x + h/2  k1)
//   k3 = f(t + 3h/4, x + 3h/4 k2)
//   x+ = x + h (2/9 k1 + 1/3 k2 + 4/9 k3)
// (The embedded second-order estimate is not needed at a fixed step.)
//
// State is an Eigen vector (fixed or dynamic size) or double. Work vectors are allocated
// once in the constructor, so step() never allocates: RT-safe when f is.
// f(t, x, dx) writes dx = x'(t).

#include <utility>

namespace nanomrac::control {

template <typename State>
class Bs3 {
 public:
  /// `like` fixes the size of the work vectors (needed for dynamic-size states).
  explicit Bs3(const State& like) : k1_(like), k2_(like), k3_(like), tmp_(like) {}

  template <typename F>
  void step(F&& f, double t, double h, State& x) noexcept(noexcept(f(t, x, std::declval<State&>()))) {
    f(t, x, k1_);
    tmp_ = x + (0.5 * h) * k1_;
    f(t + 0.5 * h, tmp_, k2_);
    tmp_ = x + (0.75 * h) * k2_;
    f(t + 0.75 * h, tmp_, k3_);
    x += h * ((2.0 / 9.0) * k1_ + (1.0 / 3.0) * k2_ + (4.0 / 9.0) * k3_);
  }

 private:
  State k1_, k2_, k3_, tmp_;
};

}  // namespace nanomrac::control
