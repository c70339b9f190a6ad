#pragma once
// Runs gnuplot (Debian's gnuplot-nox, pngcairo terminal) on a script, for the PNG plots
// of the CLI. Throws std::runtime_error when gnuplot is missing or fails.

#include <string>

namespace nanomrac::cli {

/// A file in /tmp that is removed when the object goes out of scope (plot data).
class TempFile {
 public:
  explicit TempFile(const char* stem);  // throws std::runtime_error
  ~TempFile();
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;
  [[nodiscard]] const std::string& path() const { return path_; }

 private:
  std::string path_;
};

/// Writes `script` to a temporary file and runs `gnuplot` on it.
void run_gnuplot(const std::string& script);

/// Quotes a path for a gnuplot string literal.
std::string gnuplot_quote(const std::string& path);

}  // namespace nanomrac::cli
