#include "terminal.hpp"

#include <cmath>
#include <unistd.h>

namespace nanomrac::cli {

std::string format_duration(double s) {
  char b[64];
  if (!std::isfinite(s) || s < 0) return "?";
  if (s < 10) std::snprintf(b, sizeof b, "%.1f s", s);
  else if (s < 60) std::snprintf(b, sizeof b, "%.0f s", s);
  else if (s < 3600) std::snprintf(b, sizeof b, "%d min %d s", static_cast<int>(s / 60), static_cast<int>(s) % 60);
  else std::snprintf(b, sizeof b, "%d h %d min", static_cast<int>(s / 3600), static_cast<int>(s / 60) % 60);
  return b;
}

ProgressBar::ProgressBar(std::string label) : ProgressBar(std::move(label), isatty(STDERR_FILENO) == 1) {}

ProgressBar::ProgressBar(std::string label, bool terminal, std::FILE* to, double delay_s)
    : label_(std::move(label)), terminal_(terminal), to_(to), delay_s_(delay_s >= 0.0 ? delay_s : terminal ? 0.5 : 1.0) {}

ProgressBar::~ProgressBar() {
  if (terminal_ && drawing_) std::fputs("\r\033[K", to_);
}

void ProgressBar::update(std::size_t done, std::size_t total, const std::string& extra) {
  if (total == 0) return;
  const auto now = std::chrono::steady_clock::now();
  const int pct = static_cast<int>(100 * std::min(done, total) / total);
  const double elapsed = std::chrono::duration<double>(now - t0_).count();
  const std::string left = done > 0 ? format_duration(elapsed * static_cast<double>(total - std::min(done, total)) / static_cast<double>(done)) + " left"
                                    : std::string("time left unknown");
  // Nothing for a call that ends quickly (as git's delayed progress): from 0.5 s on a terminal, 1 s in a pipe.
  if (elapsed < delay_s_ && !drawing_ && last_tenth_ == 0) return;
  if (terminal_) {
    // Redrawn when the percentage or the extra changes, at most every 100 ms for the extra alone.
    if (pct == last_percent_ && (extra == last_extra_ || now - drawn_ < std::chrono::milliseconds(100))) return;
    last_percent_ = pct;
    last_extra_ = extra;
    drawn_ = now;
    drawing_ = true;
    constexpr int kWidth = 30;
    const int fill = pct * kWidth / 100;
    std::fprintf(to_, "\r\033[K%s [%.*s%*s] %3d %%  %s, %s%s%s", label_.c_str(), fill, "##############################", kWidth - fill,
                 "", pct, format_duration(elapsed).c_str(), left.c_str(), extra.empty() ? "" : "  ", extra.c_str());
  } else {
    const int tenth = pct / 10;
    if (tenth <= last_tenth_) return;
    last_tenth_ = tenth;
    std::fprintf(to_, "%s: %d %% after %s, %s%s%s\n", label_.c_str(), tenth * 10, format_duration(elapsed).c_str(), left.c_str(),
                 extra.empty() ? "" : "; ", extra.c_str());
  }
  std::fflush(to_);
}

void ProgressBar::waiting(const std::string& why) {
  if (why == last_wait_) return;
  last_wait_ = why;
  if (terminal_ && drawing_) std::fputs("\r\033[K", to_);
  drawing_ = false;
  last_percent_ = -1;
  std::fprintf(to_, "%s: waiting: %s\n", label_.c_str(), why.c_str());
  std::fflush(to_);
}

}  // namespace nanomrac::cli
