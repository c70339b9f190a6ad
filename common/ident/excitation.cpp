#include "ident/excitation.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <random>
#include <stdexcept>

#include <unsupported/Eigen/FFT>

#include "control/mrc_design.hpp"

namespace nanomrac::ident {
namespace {

using control::format_number;
constexpr double kPi = 3.14159265358979323846;

[[noreturn]] void bad(const std::string& what) { throw std::invalid_argument(what); }

/// x = offset + amplitude e over the record, e scaled to a peak of 1.
void scale_to_peak(std::vector<double>& e) {
  double peak = 0.0;
  for (double v : e) peak = std::max(peak, std::abs(v));
  if (peak > 0.0)
    for (double& v : e) v /= peak;
}

/// Real signal of n samples from the lines `bins` (0 < bin < n/2) with amplitudes and phases.
std::vector<double> from_lines(int n, const std::vector<int>& bins, const std::vector<double>& amp,
                               const std::vector<double>& phase) {
  std::vector<std::complex<double>> spec(static_cast<std::size_t>(n)), t(static_cast<std::size_t>(n));
  for (std::size_t i = 0; i < bins.size(); ++i) {
    const auto c = std::polar(amp[i], phase[i]);
    spec[static_cast<std::size_t>(bins[i])] = c;
    spec[static_cast<std::size_t>(n - bins[i])] = std::conj(c);
  }
  Eigen::FFT<double> fft;
  fft.inv(t.data(), spec.data(), n);
  std::vector<double> e(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) e[static_cast<std::size_t>(k)] = t[static_cast<std::size_t>(k)].real();
  return e;
}

/// The DFT bins of n samples at fs within [f_lo, f_hi], at least bin 1 and below n/2.
std::pair<int, int> bin_range(int n, double fs, double f_lo, double f_hi) {
  const int lo = std::max(1, static_cast<int>(std::ceil(f_lo * n / fs)));
  const int hi = std::min((n - 1) / 2, static_cast<int>(std::floor(f_hi * n / fs)));
  return {lo, hi};
}

std::vector<double> periodic(const std::vector<double>& one, int settle, int periods) {
  std::vector<double> e;
  e.reserve(one.size() * static_cast<std::size_t>(settle + periods));
  for (int p = 0; p < settle + periods; ++p) e.insert(e.end(), one.begin(), one.end());
  return e;
}

}  // namespace

std::uint32_t maximal_taps(int bits) {
  if (bits < 2 || bits > 24) bad("PRBS bits = " + std::to_string(bits) + " is out of range [2, 24]");
  // Galois masks of maximal-length sequences (each checked below; a wrong one is searched past).
  static constexpr std::uint32_t kKnown[] = {0,      0,      0x3,     0x6,     0xC,     0x14,    0x30,   0x60,   0xB8,
                                             0x110,  0x240,  0x500,   0x829,   0x100D,  0x2015,  0x6000, 0xD008, 0x12000,
                                             0x20400, 0x40023, 0x90000, 0x140000, 0x300000, 0x420000, 0xE10000};
  const std::uint32_t n = (1u << bits) - 1u;
  auto period = [&](std::uint32_t taps) {
    std::uint32_t reg = 1, k = 0;
    do {
      reg = (reg & 1u) ? (reg >> 1) ^ taps : reg >> 1;
      ++k;
    } while (reg != 1u && k <= n);
    return k;
  };
  if (period(kKnown[bits]) == n) return kKnown[bits];
  for (std::uint32_t taps = (1u << (bits - 1)) | 1u; taps <= n; taps += 2)
    if (period(taps) == n) return taps;
  bad("no maximal-length PRBS of " + std::to_string(bits) + " bits");  // (there is one for every n)
}

const char* to_string(ExcitationKind k) noexcept {
  switch (k) {
    case ExcitationKind::kNoise: return "noise";
    case ExcitationKind::kChirp: return "chirp";
    case ExcitationKind::kPrbs: return "prbs";
    case ExcitationKind::kMultisine: return "multisine";
    case ExcitationKind::kSine: return "sine";
  }
  return "?";
}

ExcitationKind parse_excitation_kind(const std::string& s) {
  for (auto k : {ExcitationKind::kNoise, ExcitationKind::kChirp, ExcitationKind::kPrbs, ExcitationKind::kMultisine,
                 ExcitationKind::kSine})
    if (s == to_string(k)) return k;
  bad("excitation '" + s + "': one of noise, chirp, prbs, multisine, sine");
}

void validate(const ExcitationSpec& s, const std::string& prefix) {
  const std::string& p = prefix;
  if (!std::isfinite(s.fs) || s.fs <= 0.0 || s.fs > 1e6) bad(p + "fs = " + format_number(s.fs) + " Hz is out of range (0, 1e6]");
  if (!std::isfinite(s.amplitude) || s.amplitude <= 0.0 || s.amplitude > 1000.0)
    bad(p + "excitation_amplitude = " + format_number(s.amplitude) + " is out of range (0, 1000]");
  if (!std::isfinite(s.offset) || std::abs(s.offset) > 1000.0)
    bad(p + "excitation_offset = " + format_number(s.offset) + " is out of range [-1000, 1000]");
  if (!std::isfinite(s.f_lo_hz) || s.f_lo_hz <= 0.0) bad(p + "f_lo_hz = " + format_number(s.f_lo_hz) + " Hz: must be > 0");
  if (!std::isfinite(s.f_hi_hz) || s.f_hi_hz <= s.f_lo_hz || s.f_hi_hz >= s.fs / 2.0)
    bad(p + "f_hi_hz = " + format_number(s.f_hi_hz) + " Hz is out of range (f_lo_hz = " + format_number(s.f_lo_hz) +
        ", fs/2 = " + format_number(s.fs / 2.0) + ")");
  if (s.kind != ExcitationKind::kSine) {
    if (s.period < 64 || s.period > (1 << 20))
      bad(p + "excitation_period = " + std::to_string(s.period) + " samples is out of range [64, 1048576]");
    if (s.f_lo_hz < s.fs / s.period)
      bad(p + "f_lo_hz = " + format_number(s.f_lo_hz) + " Hz is below the resolution fs / excitation_period = " +
          format_number(s.fs / s.period) + " Hz (a longer period)");
    const int min_periods = s.kind == ExcitationKind::kNoise ? 2 : 1;
    if (s.periods < min_periods || s.periods > 1000)
      bad(p + "excitation_periods = " + std::to_string(s.periods) + " is out of range [" + std::to_string(min_periods) + ", 1000]");
    if (s.settle_periods < 0 || s.settle_periods > 100)
      bad(p + "excitation_settle_periods = " + std::to_string(s.settle_periods) + " is out of range [0, 100]");
  }
  if (s.kind == ExcitationKind::kMultisine || s.kind == ExcitationKind::kSine)
    if (s.lines < 1 || s.lines > 10000) bad(p + "excitation_lines = " + std::to_string(s.lines) + " is out of range [1, 10000]");
  if (s.kind == ExcitationKind::kSine) {
    if (s.cycles < 2 || s.cycles > 10000) bad(p + "excitation_cycles = " + std::to_string(s.cycles) + " is out of range [2, 10000]");
    if (!std::isfinite(s.settle_s) || s.settle_s < 0.0 || s.settle_s > 60.0)
      bad(p + "excitation_settle_s = " + format_number(s.settle_s) + " s is out of range [0, 60]");
  }
  if (s.kind == ExcitationKind::kPrbs) {
    const long chip = std::lround(s.fs / (2.5 * s.f_hi_hz));
    if (chip < 1) bad(p + "f_hi_hz = " + format_number(s.f_hi_hz) + " Hz: a PRBS chip would be shorter than a sample (at most fs / 2.5)");
    if (3 * chip > s.period)
      bad(p + "excitation_period = " + std::to_string(s.period) + " samples holds no PRBS of 3 chips of " + std::to_string(chip) + " samples");
  }
}

namespace {

/// A PRBS's chip (samples) and register bits for `s`.
std::pair<int, int> prbs_layout(const ExcitationSpec& s) {
  const int chip = static_cast<int>(std::lround(s.fs / (2.5 * s.f_hi_hz)));
  int bits = 2;
  while (bits < 20 && ((1 << (bits + 1)) - 1) * chip <= s.period) ++bits;
  return {chip, bits};
}

/// A stepped sine's steps (their frequencies moved to whole samples for `cycles` cycles).
std::vector<SineStep> sine_steps(const ExcitationSpec& s) {
  std::vector<SineStep> steps;
  std::uint64_t k = 0;
  for (int i = 0; i < s.lines; ++i) {
    const double f0 = s.lines == 1 ? s.f_lo_hz : s.f_lo_hz * std::pow(s.f_hi_hz / s.f_lo_hz, static_cast<double>(i) / (s.lines - 1));
    const auto m = static_cast<std::uint64_t>(std::max<long>(1, std::lround(s.cycles * s.fs / f0)));
    SineStep st;
    st.f_hz = s.cycles * s.fs / static_cast<double>(m);
    if (!steps.empty() && std::abs(st.f_hz - steps.back().f_hz) < 1e-9) continue;
    st.start = k;
    st.settle = static_cast<std::uint64_t>(std::ceil(std::max(s.settle_s, 3.0 / st.f_hz) * s.fs));
    st.samples = m;
    k += st.settle + st.samples;
    steps.push_back(st);
  }
  return steps;
}

}  // namespace

std::uint64_t excitation_length(const ExcitationSpec& s) {
  validate(s);
  const auto settle = static_cast<std::uint64_t>(s.settle_periods), periods = static_cast<std::uint64_t>(s.periods);
  const auto period = static_cast<std::uint64_t>(s.period);
  switch (s.kind) {
    case ExcitationKind::kNoise: return settle * period + (periods + 1) * (period / 2);
    case ExcitationKind::kChirp:
    case ExcitationKind::kMultisine: return (settle + periods) * period;
    case ExcitationKind::kPrbs: {
      const auto [chip, bits] = prbs_layout(s);
      return (settle + periods) * static_cast<std::uint64_t>(((1 << bits) - 1) * chip);
    }
    case ExcitationKind::kSine: {
      const auto st = sine_steps(s);
      return st.empty() ? 0 : st.back().start + st.back().settle + st.back().samples;
    }
  }
  return 0;
}

Excitation make_excitation(const ExcitationSpec& s) {
  validate(s);
  Excitation x;
  x.spec = s;
  std::vector<double> e;
  switch (s.kind) {
    case ExcitationKind::kNoise: {
      // One record of settle + (periods + 1) / 2 segments (50 % overlap), every bin within the
      // band a Gaussian line (Rayleigh amplitude, uniform phase): white in the band, nothing outside.
      x.period = s.period;
      const int half = s.period / 2;
      const int n = s.settle_periods * s.period + (s.periods + 1) * half;
      const auto [lo, hi] = bin_range(n, s.fs, s.f_lo_hz, s.f_hi_hz);
      if (hi < lo) bad("the band [" + format_number(s.f_lo_hz) + ", " + format_number(s.f_hi_hz) + "] Hz holds no DFT bin");
      std::mt19937_64 rng(s.seed);
      std::normal_distribution<double> g;
      std::vector<int> bins;
      std::vector<double> amp, phase;
      for (int b = lo; b <= hi; ++b) {
        const std::complex<double> c(g(rng), g(rng));
        bins.push_back(b);
        amp.push_back(std::abs(c));
        phase.push_back(std::arg(c));
      }
      e = from_lines(n, bins, amp, phase);
      x.measured_from = static_cast<std::uint64_t>(s.settle_periods) * static_cast<std::uint64_t>(s.period);
      break;
    }
    case ExcitationKind::kChirp: {
      // A logarithmic sweep, phase 2 pi f_lo T / ln(f_hi/f_lo) (exp(t ln(f_hi/f_lo) / T) - 1).
      x.period = s.period;
      const double T = s.period / s.fs, L = std::log(s.f_hi_hz / s.f_lo_hz);
      std::vector<double> one(static_cast<std::size_t>(s.period));
      for (int k = 0; k < s.period; ++k) {
        const double t = k / s.fs;
        one[static_cast<std::size_t>(k)] = std::sin(2.0 * kPi * s.f_lo_hz * T / L * (std::exp(t * L / T) - 1.0));
      }
      e = periodic(one, s.settle_periods, s.periods);
      x.measured_from = static_cast<std::uint64_t>(s.settle_periods) * static_cast<std::uint64_t>(s.period);
      break;
    }
    case ExcitationKind::kPrbs: {
      // A maximal-length LFSR of n bits (2^n - 1 chips), n the largest with (2^n - 1) chip <= period.
      const auto [chip, bits] = prbs_layout(s);
      x.chip = chip;
      const int chips = (1 << bits) - 1;
      const std::uint32_t taps = maximal_taps(bits);
      x.period = chips * x.chip;
      if (s.f_lo_hz < s.fs / x.period)
        bad("f_lo = " + format_number(s.f_lo_hz) + " Hz is below the PRBS's resolution fs / period = " +
            format_number(s.fs / x.period) + " Hz (a longer period)");
      std::vector<double> one;
      one.reserve(static_cast<std::size_t>(x.period));
      std::uint32_t reg = 1;
      for (int c = 0; c < chips; ++c) {
        const double v = (reg & 1u) ? 1.0 : -1.0;
        reg = (reg & 1u) ? (reg >> 1) ^ taps : reg >> 1;
        for (int i = 0; i < x.chip; ++i) one.push_back(v);
      }
      e = periodic(one, s.settle_periods, s.periods);
      x.measured_from = static_cast<std::uint64_t>(s.settle_periods) * static_cast<std::uint64_t>(x.period);
      break;
    }
    case ExcitationKind::kMultisine: {
      x.period = s.period;
      const auto [lo, hi] = bin_range(s.period, s.fs, s.f_lo_hz, s.f_hi_hz);
      if (hi < lo) bad("the band [" + format_number(s.f_lo_hz) + ", " + format_number(s.f_hi_hz) + "] Hz holds no DFT bin");
      std::vector<int> bins;
      for (int i = 0; i < s.lines; ++i) {
        const double f = s.lines == 1 ? lo : lo * std::pow(static_cast<double>(hi) / lo, static_cast<double>(i) / (s.lines - 1));
        const int b = static_cast<int>(std::lround(f));
        if (bins.empty() || b > bins.back()) bins.push_back(b);
      }
      std::vector<double> amp(bins.size(), 1.0), phase(bins.size());
      const double K = static_cast<double>(bins.size());
      for (std::size_t i = 0; i < bins.size(); ++i) phase[i] = -kPi * static_cast<double>(i) * static_cast<double>(i + 1) / K;
      auto one = from_lines(s.period, bins, amp, phase);
      scale_to_peak(one);
      e = periodic(one, s.settle_periods, s.periods);
      x.measured_from = static_cast<std::uint64_t>(s.settle_periods) * static_cast<std::uint64_t>(s.period);
      break;
    }
    case ExcitationKind::kSine: {
      x.steps = sine_steps(s);
      double phase = 0.0;
      for (const SineStep& st : x.steps) {
        const double w = 2.0 * kPi * st.f_hz / s.fs;
        for (std::uint64_t j = 0; j < st.settle + st.samples; ++j) {
          e.push_back(std::sin(phase));
          phase = std::fmod(phase + w, 2.0 * kPi);
        }
      }
      break;
    }
  }
  if (s.kind == ExcitationKind::kNoise) scale_to_peak(e);
  x.x.resize(e.size());
  for (std::size_t k = 0; k < e.size(); ++k) x.x[k] = s.offset + s.amplitude * e[k];
  if (x.x.size() != excitation_length(s)) throw std::logic_error("excitation_length disagrees with the excitation made");
  return x;
}

}  // namespace nanomrac::ident
