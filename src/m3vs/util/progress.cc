#include "m3vs/util/progress.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>

namespace m3vs {

ProgressBar::ProgressBar(std::string label, int64_t total, std::string unit, bool enabled)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      enabled_(enabled),
      tty_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_ - std::chrono::hours(1)) {
  if (tty_) min_print_seconds_ = 0.1;
}

ProgressBar::~ProgressBar() {
  if (!finished_ && done_ > 0) Finish();
}

double ProgressBar::ElapsedSeconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

std::string ProgressBar::FormatDuration(double s) {
  char buf[32];
  if (!std::isfinite(s) || s < 0) return "?";
  if (s < 60) {
    std::snprintf(buf, sizeof(buf), "%.1fs", s);
  } else if (s < 3600) {
    std::snprintf(buf, sizeof(buf), "%dm%02ds", int(s) / 60, int(s) % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%dh%02dm", int(s) / 3600, (int(s) % 3600) / 60);
  }
  return buf;
}

void ProgressBar::Tick(int64_t n, const std::string& status) {
  std::lock_guard<std::mutex> lock(mutex_);
  done_ += n;
  if (!status.empty()) status_ = status;
  const auto now = std::chrono::steady_clock::now();
  const bool last = total_ > 0 && done_ >= total_;
  if (last || std::chrono::duration<double>(now - last_print_).count() >= min_print_seconds_) {
    last_print_ = now;
    Print(false);
  }
}

void ProgressBar::Finish(const std::string& status) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  if (!status.empty()) status_ = status;
  Print(true);
}

void ProgressBar::Print(bool final_line) {
  if (!enabled_) return;
  const double elapsed = ElapsedSeconds();
  const double rate = elapsed > 0 ? done_ / elapsed : 0.0;
  std::string bar;
  if (total_ > 0) {
    const int width = 24;
    const int filled = int(width * std::min<double>(1.0, double(done_) / total_));
    bar = "[" + std::string(filled, '#') + std::string(width - filled, '.') + "] ";
  }
  char counts[160];
  if (total_ > 0) {
    const double eta = rate > 0 ? (total_ - done_) / rate : NAN;
    std::snprintf(counts,
                  sizeof(counts),
                  "%lld/%lld %s, %.2f %s/s, %s %s",
                  static_cast<long long>(done_),
                  static_cast<long long>(total_),
                  unit_.c_str(),
                  rate,
                  unit_.c_str(),
                  final_line ? "took" : "ETA",
                  FormatDuration(final_line ? elapsed : eta).c_str());
  } else {
    std::snprintf(counts,
                  sizeof(counts),
                  "%lld %s, %.2f %s/s, %s",
                  static_cast<long long>(done_),
                  unit_.c_str(),
                  rate,
                  unit_.c_str(),
                  FormatDuration(elapsed).c_str());
  }
  const std::string line = label_ + " " + bar + counts + (status_.empty() ? "" : "  " + status_);
  if (tty_) {
    std::fprintf(stderr, "\r\033[2K%s%s", line.c_str(), final_line ? "\n" : "");
  } else {
    std::fprintf(stderr, "%s\n", line.c_str());
  }
  std::fflush(stderr);
}

}  // namespace m3vs
