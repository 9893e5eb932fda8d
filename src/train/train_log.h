#pragma once
// What an F-Model run writes about itself: train_log.csv (every loss term, the gradient
// norm and the training seconds, every step), val_log.csv (the paper's metrics of each
// validation, with the mean-pose baseline), the live progress line on a terminal and one
// log line every train.log_every steps with each term's mean over those steps. A resumed
// run keeps the rows of the steps before its start and writes the rest again.
#include <chrono>
#include <cstdint>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "train/config.h"
#include "train/metrics.h"
#include "train/train_step.h"

namespace diva::train {

// Keeps the header and the CSV rows whose first column (the step) is below `step`.
void truncate_csv(const std::string& path, int64_t step);

class TrainLog {
 public:
  // The logs of the run in cfg.train.out_dir starting after `start_step` steps (0: new
  // files), whose earlier part trained `seconds_before` seconds. The clock starts here.
  // progress: the live progress line on stdout (a terminal only).
  TrainLog(const TrainConfig& cfg, int64_t start_step, double seconds_before,
           std::function<void(const std::string&)> log, bool progress);

  // Step `step` (1-based: steps done) gave `r`.
  void step(int64_t step, const StepResult& r);
  // The validation at `step`.
  void validation(int64_t step, const Metrics& val, const Metrics& baseline);
  // Seconds spent outside training (validation): left out of the training seconds.
  void exclude(double seconds) { excluded_ += seconds; }

  double seconds() const { return seconds_; }  // the run's training seconds up to the latest step
  const std::vector<std::string>& term_names() const { return names_; }
  // The per-term means ("total" last) of the first and the latest log window; empty until
  // the first log line.
  const std::vector<double>& first_terms() const { return first_; }
  const std::vector<double>& last_terms() const { return last_; }

 private:
  TrainConfig cfg_;
  std::function<void(const std::string&)> log_;
  bool tty_;
  int64_t start_step_;
  double seconds_before_, seconds_, excluded_ = 0;
  std::chrono::steady_clock::time_point t0_;
  std::ofstream train_csv_, val_csv_;
  bool header_;
  std::vector<std::string> names_;
  std::vector<double> window_sum_, first_, last_;
  int64_t window_n_ = 0;
};

}  // namespace diva::train
