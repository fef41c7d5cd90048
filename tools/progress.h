#pragma once
// A one-line progress bar on stderr (redrawn in place on a terminal, a line per 10% otherwise).

#include <chrono>
#include <cstdio>
#include <string>

#include <unistd.h>

namespace don::tools {

class ProgressBar {
 public:
  explicit ProgressBar(std::string label)
      : label_(std::move(label)), start_(std::chrono::steady_clock::now()),
        tty_(::isatty(2)) {}

  void Update(int done, int total, const char* unit) {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    const int width = 30;
    const int filled = total > 0 ? width * done / total : 0;
    const double eta = done > 0 ? elapsed * (total - done) / done : 0;
    const int decile = total > 0 ? 10 * done / total : 0;
    if (!tty_ && decile == last_decile_ && done != total) return;
    last_decile_ = decile;
    std::fprintf(stderr, "%s[%s] [%s%s] %d/%d %s  %.1f s  ETA %.0f s%s", tty_ ? "\r" : "",
                 label_.c_str(), std::string(filled, '#').c_str(),
                 std::string(width - filled, ' ').c_str(), done, total, unit, elapsed, eta,
                 tty_ ? "" : "\n");
    std::fflush(stderr);
  }
  void Finish() {
    if (tty_) std::fprintf(stderr, "\n");
  }

 private:
  std::string label_;
  std::chrono::steady_clock::time_point start_;
  bool tty_;
  int last_decile_ = -1;
};

}  // namespace don::tools
