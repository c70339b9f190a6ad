#pragma once
// How a fields.def entry is read and written, whatever its type, so that each mapping
// (YAML, DDS, proto, the key table) is one expansion of fields.def:
//   - field_value(ref): the field's value as every wire and the YAML carry it;
//   - set_field(ref, v): sets it from such a value;
//   - to_wire<W>(v) / from_wire(ref, w, key): to and from a wire's type W (the DDS
//     message's or the proto's), for numbers, the configuration's enums (config/enums.hpp:
//     the wire number is the enumerator's position + 1) and the three-number fields.
// A field's ref is a member of the ServiceConfig `c`, or config::hz(member) for an angular
// frequency (rad/s in the domain, as the paper's equations have it) that every wire and
// the YAML give in Hz.
#include <array>
#include <climits>
#include <cstdint>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>

#include <Eigen/Core>

#include "config/enums.hpp"
#include "control/plant_model.hpp"

namespace nanomrac::config {

/// The three-number fields (the gains [g_b0, g_a1, g_a0]).
using Triple = Eigen::Vector3d;

/// A run's optional keys: an enum (0 on the wire: not given) or plant parameters (all 0 on
/// the DDS wire: not given).
template <class T>
struct IsOptional : std::false_type {
  using Value = T;
};
template <class T>
struct IsOptional<std::optional<T>> : std::true_type {
  using Value = T;
};

/// An angular frequency member (rad/s) seen in Hz.
struct HzOf {
  double& omega;
};
struct HzOfConst {
  const double& omega;
};
inline HzOf hz(double& omega) { return {omega}; }
inline HzOfConst hz(const double& omega) { return {omega}; }

template <class T>
const T& field_value(const T& member) {
  return member;
}
inline double field_value(HzOf f) { return f.omega / (2.0 * std::numbers::pi); }
inline double field_value(HzOfConst f) { return f.omega / (2.0 * std::numbers::pi); }

template <class T, class V>
void set_field(T& member, const V& v) {
  member = v;
}
inline void set_field(HzOf f, double v) { f.omega = 2.0 * std::numbers::pi * v; }

/// A field's value (field_value) on a wire of type W.
template <class W, class V>
W to_wire(const V& v) {
  if constexpr (ConfigEnum<V>) {
    return static_cast<W>(wire_number(v));
  } else if constexpr (std::is_same_v<V, Triple>) {
    return W{v[0], v[1], v[2]};
  } else if constexpr (std::is_same_v<V, std::optional<control::PlantParameters>>) {
    W w{};
    if (v) w.b0(v->b0), w.a1(v->a1), w.a0(v->a0);
    return w;
  } else if constexpr (IsOptional<V>::value) {
    return v ? to_wire<W>(*v) : W{};
  } else if constexpr (std::is_same_v<V, std::string>) {
    return W(v);
  } else {
    return static_cast<W>(v);
  }
}

/// A wire's value into a field: integers range-checked into an int, 0 of an enum
/// (UNSPECIFIED) leaves the field as it is, an unknown enum number is refused naming key.
template <class Ref, class W>
void from_wire(Ref&& ref, const W& w, const std::string& key) {
  using V = std::remove_cvref_t<decltype(field_value(ref))>;
  if constexpr (ConfigEnum<V>) {
    if (const auto e = from_wire_number<V>(key, static_cast<int>(w))) set_field(ref, *e);
  } else if constexpr (std::is_same_v<V, int> && std::is_integral_v<W>) {
    if (static_cast<std::uint64_t>(w) > static_cast<std::uint64_t>(INT_MAX))
      throw std::invalid_argument(key + " = " + std::to_string(w) + " is out of range (at most " +
                                  std::to_string(INT_MAX) + ")");
    set_field(ref, static_cast<int>(w));
  } else if constexpr (std::is_same_v<V, Triple>) {
    set_field(ref, Triple(w[0], w[1], w[2]));
  } else if constexpr (std::is_same_v<V, std::optional<control::PlantParameters>>) {
    if (w.b0() == 0.0 && w.a1() == 0.0 && w.a0() == 0.0) set_field(ref, V{});
    else set_field(ref, V{control::PlantParameters{w.b0(), w.a1(), w.a0()}});
  } else if constexpr (IsOptional<V>::value) {
    using E = typename IsOptional<V>::Value;
    set_field(ref, V{from_wire_number<E>(key, static_cast<int>(w))});
  } else if constexpr (std::is_same_v<V, std::string>) {
    if constexpr (requires { w.to_string(); }) set_field(ref, std::string(w.to_string()));
    else set_field(ref, std::string(w));
  } else {
    set_field(ref, static_cast<V>(w));
  }
}

}  // namespace nanomrac::config
