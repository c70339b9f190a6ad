#pragma once
// Excitation signals for measuring the stage's frequency response (issue 24; the paper's
// Section II measured Fig. 3 with band-limited white noise and fitted Table I to it, and Fig. 4
// with a 10 Hz sinusoid at several amplitudes).
//
// Every excitation is a table of samples x_k = offset + amplitude * e_k, |e_k| <= 1, computed at
// configure time (a run plays it: the loop's waveform table, or the DAC directly in open loop),
// with the layout its analysis needs (frf.hpp):
//   noise     band-limited white noise: Gaussian lines of random phase on every DFT bin of
//             the record within [f_lo, f_hi] (nothing outside), scaled to a peak of 1; one
//             settling segment, then `periods` Welch segments of `period` samples
//             (50 % overlap: the record is settle + (periods + 1) / 2 segments);
//   chirp     a logarithmic sweep from f_lo to f_hi over one period, repeated;
//   prbs      a maximal-length binary sequence (+-1) whose chips last `chip` samples,
//             chip = round(fs / (2.5 f_hi)) (flat to within 3 dB up to f_hi), repeated;
//   multisine equal lines on `lines` log-spaced bins of the period within [f_lo, f_hi],
//             Schroeder's phases (a low crest factor), scaled to a peak of 1, repeated;
//   sine      stepped sine: `lines` frequencies log-spaced in [f_lo, f_hi], each moved so
//             that `cycles` cycles last a whole number of samples, each held for a settling
//             time (settle_s, and at least 3 cycles) and then `cycles` measured cycles; the
//             phase continuous from one step to the next.
// The periodic kinds (chirp, prbs, multisine) play `settle_periods` periods first (the
// transient), then `periods` measured ones: the response is periodic there and each period's
// DFT is exact (no leakage).
// Units: the caller's — V of the DAC (at the amplifier's output scale, as u) in open loop, um
// of the reference in closed loop; Hz, s. Configure time (allocates); throws
// std::invalid_argument naming the bad value and its range.
#include <cstdint>
#include <string>
#include <vector>

namespace nanomrac::ident {

enum class ExcitationKind { kNoise, kChirp, kPrbs, kMultisine, kSine };
const char* to_string(ExcitationKind k) noexcept;
/// noise | chirp | prbs | multisine | sine; throws std::invalid_argument naming the allowed values.
ExcitationKind parse_excitation_kind(const std::string& s);

/// The defaults are `mrac ident`'s (docs/ident.md): a multisine of 2 V (open loop: below the
/// twin's first play operator) on 60 lines in 20-2000 Hz, 16 periods of 8192 samples.
struct ExcitationSpec {
  ExcitationKind kind = ExcitationKind::kMultisine;
  double amplitude = 2.0;  // the peak of e (x = offset + amplitude e)
  double offset = 0.0;
  double f_lo_hz = 20.0, f_hi_hz = 2000.0;
  double fs = 40000.0;
  int period = 8192;       // samples of a period (chirp, prbs: its nearest 2^n - 1 chips, multisine) or of a Welch segment
  int periods = 16;        // measured periods (noise: Welch segments, 50 % overlap)
  int settle_periods = 1;  // periods (segments) played before the measured ones
  int lines = 60;          // multisine lines, stepped-sine frequencies
  int cycles = 40;         // stepped sine: measured cycles per frequency
  double settle_s = 0.1;   // stepped sine: settling per frequency (and >= 3 cycles)
  std::uint64_t seed = 1;  // noise
};
/// Throws std::invalid_argument naming the bad value by its key (the run's YAML key:
/// excitation_amplitude, f_lo_hz, ...; `prefix` before it, e.g. "experiment.") and its range.
void validate(const ExcitationSpec& s, const std::string& prefix = "");

/// The samples of the excitation of `s` (what make_excitation gives, without computing it).
/// Throws as validate().
std::uint64_t excitation_length(const ExcitationSpec& s);

/// One frequency of a stepped sine: its samples [start, start + settle) settle, the next
/// `samples` (a whole number of cycles) are measured.
struct SineStep {
  double f_hz = 0.0;
  std::uint64_t start = 0, settle = 0, samples = 0;
};

struct Excitation {
  ExcitationSpec spec;
  std::vector<double> x;          // offset + amplitude e_k, the whole record
  std::uint64_t measured_from = 0;  // periodic kinds and noise: the first measured sample
  int period = 0;                 // samples of a period (segment); prbs: chips x chip
  int chip = 0;                   // prbs: samples per chip
  std::vector<SineStep> steps;    // stepped sine
  [[nodiscard]] double duration_s() const { return static_cast<double>(x.size()) / spec.fs; }
};

/// The Galois mask (right shift, XOR when the bit shifted out is 1) of a maximal-length
/// sequence of `bits` bits, 2 .. 24: its register runs through all 2^bits - 1 non-zero states.
std::uint32_t maximal_taps(int bits);

/// The excitation of `s` (validated).
Excitation make_excitation(const ExcitationSpec& s);

}  // namespace nanomrac::ident
