#pragma once
// Terminal helpers for the CLI: a progress bar that draws only on a terminal.

#include <cstddef>
#include <cstdio>
#include <string>

namespace nanomrac::cli {

/// Draws "label [#####     ] 42 %" on stderr when stderr is a terminal; silent otherwise.
class ProgressBar {
 public:
  explicit ProgressBar(std::string label);
  ~ProgressBar();
  void update(std::size_t done, std::size_t total);

 private:
  std::string label_;
  bool enabled_;
  int last_percent_ = -1;
};

}  // namespace nanomrac::cli
