#include "twin/stage.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace nanomrac::twin {

void validate(const StageParams& p) {
  if (p.axes < 1 || p.axes > kMaxStageAxes)
    throw std::invalid_argument("stage axes = " + std::to_string(p.axes) + " is out of range [1, " +
                                std::to_string(kMaxStageAxes) + "]");
  for (int a = 0; a < p.axes; ++a) validate(p.axis[a]);
  for (int b = 0; b < p.axes; ++b)
    for (int a = 0; a < p.axes; ++a) {
      const double c = p.coupling[b][a];
      if (a == b ? c != 0.0 : !(std::abs(c) <= 0.2))
        throw std::invalid_argument("stage coupling[" + std::to_string(b) + "][" + std::to_string(a) + "] = " +
                                    std::to_string(c) + (a == b ? " must be 0 (an axis is not coupled to itself)"
                                                                : " is out of range [-0.2, 0.2] um per um"));
    }
  if (p.surface) {
    validate(*p.surface);
    if (p.axes < 2 || p.x_axis == p.y_axis || p.x_axis < 0 || p.y_axis < 0 || p.x_axis >= p.axes || p.y_axis >= p.axes)
      throw std::invalid_argument("stage surface: its x and y axes (" + std::to_string(p.x_axis) + ", " +
                                  std::to_string(p.y_axis) + ") must be two different axes of the " +
                                  std::to_string(p.axes));
  }
}

StageParams two_axis_stage() {
  StageParams p;
  p.axes = 2;
  p.axis[0] = TwinParams{};
  p.axis[1] = TwinParams{};
  for (control::PlantParameters* q : {&p.axis[1].before, &p.axis[1].after}) {
    q->b0 /= 4.0;
    q->a1 /= 2.0;
    q->a0 /= 4.0;
  }
  p.axis[1].seed = 2;  // its own sensor noise
  p.axis[2] = TwinParams{};  // z (stage.axes 3): the paper's plant, its own noise, uncoupled
  p.axis[2].seed = 3;
  p.coupling[1][0] = 0.01;
  p.coupling[0][1] = 0.005;
  SurfaceParams s;
  s.tilt_x = 0.002;
  s.tilt_y = 0.001;
  p.surface = s;
  return p;
}

StageTwin::StageTwin(const StageParams& p) : p_(p) {
  validate(p);
  for (int a = 0; a < p.axes; ++a) {
    TwinParams t = p.axis[a];
    bool any = false;
    for (int b = 0; b < p.axes; ++b) any |= b != a && p.coupling[a][b] != 0.0;
    t.coupled = any;
    twin_[a] = std::make_unique<DigitalTwin>(t);
  }
  if (p.surface) surface_.emplace(*p.surface);
}

void StageTwin::read_adc(double* y) noexcept {
  // The coupled motion at the start of the sample, from every axis's own output, held over it.
  for (int b = 0; b < p_.axes; ++b) {
    double d = 0.0;
    for (int a = 0; a < p_.axes; ++a)
      if (a != b) d += p_.coupling[b][a] * twin_[a]->true_position();
    twin_[b]->set_coupling_um(d);
  }
  for (int a = 0; a < p_.axes; ++a) y[a] = twin_[a]->read_adc();
}

double StageTwin::probe_position(int b) const noexcept {
  double x = twin_[b]->true_position();
  for (int a = 0; a < p_.axes; ++a)
    if (a != b) x += p_.coupling[b][a] * twin_[a]->true_position();
  return x;
}

void StageTwin::write_dac(const double* u) noexcept {
  for (int a = 0; a < p_.axes; ++a) write_axis(a, u[a]);
}

double StageTwin::read_height() noexcept {
  return surface_ ? surface_->read(probe_position(p_.x_axis), probe_position(p_.y_axis)) : 0.0;
}

}  // namespace nanomrac::twin
