#pragma once
// Runs gnuplot (Debian's gnuplot-nox, pngcairo terminal) on a script, for the PNG plots
// of the CLI. Throws std::runtime_error when gnuplot is missing or fails.

#include <string>

namespace nanomrac::cli {

/// Writes `script` to a temporary file and runs `gnuplot` on it.
void run_gnuplot(const std::string& script);

/// Quotes a path for a gnuplot string literal.
std::string gnuplot_quote(const std::string& path);

}  // namespace nanomrac::cli
