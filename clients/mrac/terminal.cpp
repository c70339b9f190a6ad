#include "terminal.hpp"

#include <unistd.h>

namespace nanomrac::cli {

ProgressBar::ProgressBar(std::string label) : label_(std::move(label)), enabled_(isatty(STDERR_FILENO) == 1) {}

ProgressBar::~ProgressBar() {
  if (enabled_ && last_percent_ >= 0) std::fputs("\r\033[K", stderr);
}

void ProgressBar::update(std::size_t done, std::size_t total) {
  if (!enabled_ || total == 0) return;
  const int pct = static_cast<int>(100 * done / total);
  if (pct == last_percent_) return;
  last_percent_ = pct;
  constexpr int kWidth = 30;
  const int fill = pct * kWidth / 100;
  std::fprintf(stderr, "\r%s [%.*s%*s] %3d %%", label_.c_str(), fill, "##############################",
               kWidth - fill, "", pct);
  std::fflush(stderr);
}

}  // namespace nanomrac::cli
