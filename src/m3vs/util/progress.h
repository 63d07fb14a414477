// A progress bar for long work: count, rate, ETA and free-form metrics, on stderr. On a terminal
// it redraws one line; otherwise it prints a line at most every `min_print_seconds`.
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

namespace m3vs {

class ProgressBar {
 public:
  // `total` may be 0 when unknown (then no ETA is shown). `unit` names one item ("view", "it").
  ProgressBar(std::string label, int64_t total, std::string unit = "it", bool enabled = true);
  ~ProgressBar();

  // Advances by `n` items; `status` is appended (e.g. "loss 0.231"). Thread-safe.
  void Tick(int64_t n = 1, const std::string& status = "");
  // Prints the final line with the total time.
  void Finish(const std::string& status = "");

  int64_t done() const { return done_; }
  double ElapsedSeconds() const;

  // "1m05s", "3.2s": used for ETA and elapsed time.
  static std::string FormatDuration(double seconds);

 private:
  void Print(bool final_line);

  std::string label_, unit_, status_;
  int64_t total_ = 0, done_ = 0;
  bool enabled_ = true, tty_ = false, finished_ = false;
  double min_print_seconds_ = 5.0;
  std::chrono::steady_clock::time_point start_, last_print_;
  std::mutex mutex_;
};

}  // namespace m3vs
