#pragma once
// The configuration's enums, each once: its enumerators in wire order. On the DDS wire
// (idl/nanomrac.idl) and in lab.proto an enumerator's number is its position here + 1
// (0 is *_UNSPECIFIED); in YAML and in messages it is the domain's to_string text. The
// YAML, DDS and proto mappings convert through these templates, so no mapping spells an
// enumerator, and a test (Enums.WireNamesAreTheDomainTexts) checks that the IDL's and the
// proto's enumerator names are PREFIX_ + the text in capitals.
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "config/service_config.hpp"

namespace nanomrac::config {

template <class E>
struct Enumerators;  // static constexpr E kAll[]: the enumerators, in wire order

template <>
struct Enumerators<estimation::LawKind> {
  using E = estimation::LawKind;
  static constexpr E kAll[] = {E::kIntegral, E::kGradient, E::kLeastSquares};
};
template <>
struct Enumerators<estimation::PrefilterSpec::Kind> {
  using E = estimation::PrefilterSpec::Kind;
  static constexpr E kAll[] = {E::kPaper, E::kNone};
};
template <>
struct Enumerators<twin::TwinParams::Mode> {
  using E = twin::TwinParams::Mode;
  static constexpr E kAll[] = {E::kTwin, E::kIdeal};
};
template <>
struct Enumerators<loop::Clock> {
  using E = loop::Clock;
  static constexpr E kAll[] = {E::kRealtime, E::kLockstep, E::kFreerun};
};
template <>
struct Enumerators<LoopSettings::Daq> {
  using E = LoopSettings::Daq;
  static constexpr E kAll[] = {E::kDds, E::kTwin};
};
template <>
struct Enumerators<loop::ReferenceKind> {
  using E = loop::ReferenceKind;
  static constexpr E kAll[] = {E::kTriangle, E::kSine, E::kRaster, E::kMove, E::kTable, E::kExcitation};
};
template <>
struct Enumerators<ident::ExcitationKind> {
  using E = ident::ExcitationKind;
  static constexpr E kAll[] = {E::kNoise, E::kChirp, E::kPrbs, E::kMultisine, E::kSine};
};
template <>
struct Enumerators<loop::StageAxis> {
  using E = loop::StageAxis;
  static constexpr E kAll[] = {E::kX, E::kY, E::kZ};
};
template <>
struct Enumerators<scan::SlowMode> {
  using E = scan::SlowMode;
  static constexpr E kAll[] = {E::kStaircase, E::kRamp};
};

template <>
struct Enumerators<twin::SurfaceParams::Kind> {
  using E = twin::SurfaceParams::Kind;
  static constexpr E kAll[] = {E::kFlat, E::kLines, E::kGrid};
};

template <class E>
concept ConfigEnum = std::is_enum_v<E> && requires { Enumerators<E>::kAll; };

/// The YAML text of an enumerator (the domain's own to_string).
template <ConfigEnum E>
const char* text(E e) noexcept {
  return to_string(e);
}

/// "integral, gradient, least-squares".
template <ConfigEnum E>
std::string allowed_texts() {
  std::string s;
  for (E e : Enumerators<E>::kAll) s += (s.empty() ? "" : ", ") + std::string(text(e));
  return s;
}

/// The enumerator of a YAML text; throws "key = 'x' is unknown (allowed: ...)".
template <ConfigEnum E>
E parse_text(const std::string& key, const std::string& s) {
  for (E e : Enumerators<E>::kAll)
    if (s == text(e)) return e;
  throw std::invalid_argument(key + " = '" + s + "' is unknown (allowed: " + allowed_texts<E>() + ")");
}

/// The wire's number of an enumerator (1..N).
template <ConfigEnum E>
int wire_number(E e) noexcept {
  int i = 1;
  for (E x : Enumerators<E>::kAll) {
    if (x == e) return i;
    ++i;
  }
  return 0;
}

/// The enumerator of a wire number: nothing for 0 (unspecified: the caller keeps its value);
/// throws "key = n on the wire is not one of 1 (integral), ..." for any other number.
template <ConfigEnum E>
std::optional<E> from_wire_number(const std::string& key, int n) {
  constexpr int kN = static_cast<int>(std::size(Enumerators<E>::kAll));
  if (n == 0) return std::nullopt;
  if (n >= 1 && n <= kN) return Enumerators<E>::kAll[n - 1];
  std::string allowed;
  for (int i = 1; i <= kN; ++i)
    allowed += (i > 1 ? ", " : "") + std::to_string(i) + " (" + text(Enumerators<E>::kAll[i - 1]) + ")";
  throw std::invalid_argument(key + " = " + std::to_string(n) + " on the wire is not one of " + allowed);
}

}  // namespace nanomrac::config
