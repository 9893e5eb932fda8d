#include "train/train_log.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

namespace diva::train {

namespace fs = std::filesystem;

namespace {

std::string duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const int64_t t = int64_t(s + 0.5);
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ldh%02ldm", long(t / 3600), long(t / 60 % 60));
  else std::snprintf(buf, sizeof buf, "%ldm%02lds", long(t / 60), long(t % 60));
  return buf;
}

}  // namespace

void truncate_csv(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::string header, line, kept;
  std::getline(in, header);
  kept = header + "\n";
  while (std::getline(in, line)) {
    const int64_t s = std::atoll(line.c_str());
    if (s < step) kept += line + "\n";
  }
  in.close();
  std::ofstream(path, std::ios::trunc) << kept;
}

TrainLog::TrainLog(const TrainConfig& cfg, int64_t start_step, double seconds_before,
                   std::function<void(const std::string&)> log, bool progress)
    : cfg_(cfg),
      log_(std::move(log)),
      tty_(progress && isatty(STDOUT_FILENO)),
      start_step_(start_step),
      seconds_before_(seconds_before),
      seconds_(seconds_before) {
  const std::string train_path = cfg.train.out_dir + "/train_log.csv", val_path = cfg.train.out_dir + "/val_log.csv";
  const bool resumed = start_step > 0;
  if (resumed) {
    // The rows of steps 1 .. start_step and the validations at steps <= start_step stay
    // (before the split, train_log.csv lost the row of step start_step).
    truncate_csv(train_path, start_step + 1);
    truncate_csv(val_path, start_step + 1);
  }
  train_csv_.open(train_path, resumed ? std::ios::app : std::ios::trunc);
  val_csv_.open(val_path, resumed ? std::ios::app : std::ios::trunc);
  DIVA_CHECK(train_csv_ && val_csv_, "cannot write the training logs in ", cfg.train.out_dir);
  header_ = resumed && fs::file_size(train_path) > 0;
  if (!resumed || fs::file_size(val_path) == 0) {
    val_csv_ << "step";
    for (const char* who : {"blend", "baseline"})
      for (const auto& [n, v] : Metrics{}.named()) val_csv_ << "," << who << "_" << n;
    val_csv_ << "\n";
  }
  t0_ = std::chrono::steady_clock::now();
}

void TrainLog::step(int64_t step, const StepResult& r) {
  if (!header_) {
    train_csv_ << "step,lr,total";
    for (const auto& [n, v] : r.terms) train_csv_ << "," << n;
    train_csv_ << ",grad_norm,seconds\n";
    header_ = true;
  }
  if (names_.empty())
    for (const auto& [n, v] : r.terms) names_.push_back(n);
  train_csv_ << step << "," << r.lr << "," << r.total;
  if (window_sum_.empty()) window_sum_.assign(r.terms.size() + 1, 0.0);
  for (size_t i = 0; i < r.terms.size(); ++i) {
    train_csv_ << "," << r.terms[i].second;
    window_sum_[i] += r.terms[i].second;
  }
  window_sum_.back() += r.total;
  ++window_n_;
  // seconds: the run's training wall-clock up to this step (validation excluded; a resumed
  // run continues the count); scripts/ablations.sh derives equal wall-clock budgets from it.
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count() - excluded_;
  seconds_ = seconds_before_ + secs;
  train_csv_ << "," << r.grad_norm << "," << seconds_ << "\n";
  const double sps = double(step - start_step_) / std::max(secs, 1e-9);
  const std::string progress = "step " + std::to_string(step) + "/" + std::to_string(cfg_.train.steps) + " | loss " +
                               format_number("%.4f", r.total) + " | " + format_number("%.2f", sps) + " steps/s | " +
                               format_number("%.0f", sps * double(cfg_.train.batch)) + " samples/s | ETA " +
                               duration(double(cfg_.train.steps - step) / std::max(sps, 1e-9));
  if (tty_) std::printf("\r%s\033[K", progress.c_str()), std::fflush(stdout);
  if (step % cfg_.train.log_every == 0 || step == cfg_.train.steps) {
    if (tty_) std::printf("\n");
    std::vector<double> means(window_sum_.size());
    for (size_t i = 0; i < means.size(); ++i) means[i] = window_sum_[i] / double(window_n_);
    if (first_.empty()) first_ = means;
    last_ = means;
    std::string line = progress + "\n  terms (mean of " + std::to_string(window_n_) + " steps):";
    for (size_t i = 0; i < r.terms.size(); ++i) line += " " + r.terms[i].first + "=" + format_number("%.4g", means[i]);
    log_(line);
    train_csv_.flush();
    std::fill(window_sum_.begin(), window_sum_.end(), 0.0);
    window_n_ = 0;
  }
}

void TrainLog::validation(int64_t step, const Metrics& val, const Metrics& baseline) {
  val_csv_ << step;
  for (const Metrics* m : {&val, &baseline})
    for (const auto& [n, v] : m->named()) val_csv_ << "," << v;
  val_csv_ << "\n" << std::flush;
  std::string line = "val  step " + std::to_string(step) + ":";
  for (const auto& [n, v] : val.named())
    if (n != "JitterGT") line += " " + n + " " + format_metric(v);
  line += " | mean-pose baseline MJPE " + format_number("%.2f", baseline.mjpe) + " cm (" +
          format_number("%.1f", baseline.mjpe / std::max(val.mjpe, 1e-9)) + "x ours)";
  log_(line);
}

}  // namespace diva::train
