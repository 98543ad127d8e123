// A one-line progress bar on stderr for long benchmark sweeps: "[#####.....] 12/40 label".
#pragma once

#include <cstddef>
#include <iostream>
#include <string>

namespace clbvh::bench {

class Progress {
 public:
  explicit Progress(std::size_t total, std::string title = {})
      : total_(total == 0 ? 1 : total), title_(std::move(title)) {}
  /// Advances by one and redraws with `label`.
  void step(const std::string& label) {
    ++done_;
    draw(label);
  }
  void draw(const std::string& label) const {
    constexpr std::size_t kWidth = 30;
    const std::size_t filled = std::min(kWidth, done_ * kWidth / total_);
    std::string bar(filled, '#');
    bar.append(kWidth - filled, '.');
    std::string text = label.size() > 60 ? label.substr(0, 60) : label;
    text.append(60 - text.size(), ' ');
    std::cerr << "\r" << title_ << "[" << bar << "] " << done_ << "/" << total_ << " " << text
              << std::flush;
  }
  void finish() const { std::cerr << "\n"; }

 private:
  std::size_t total_;
  std::size_t done_ = 0;
  std::string title_;
};

}  // namespace clbvh::bench
