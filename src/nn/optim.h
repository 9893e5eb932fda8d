#pragma once
// Optimizers (Adam, AdamW), gradient-norm clipping and learning-rate schedules.
//
// State is keyed by parameter name, never by pointer, and the step counter advances once
// per step() for all parameters together (PyTorch keeps it per tensor; the values agree
// because every parameter steps every time).
#include <map>
#include <string>

#include "nn/module.h"

namespace diva::h5 {
class File;
}

namespace diva::nn {

struct AdamOptions {
  double lr = 1e-3;
  double beta1 = 0.9, beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.0;
  bool decoupled = false;  // AdamW: decay the weights directly instead of via the gradient
};

class Adam {
 public:
  Adam(NamedTensors params, AdamOptions opt);
  // One update of every parameter that has a gradient (PyTorch 1.13's Adam/AdamW formula).
  void step();
  void zero_grad();
  void set_lr(double lr) { opt_.lr = lr; }
  double lr() const { return opt_.lr; }
  int64_t step_count() const { return step_; }
  const AdamOptions& options() const { return opt_; }

  // Moments under <group>/m/<dotted name> and <group>/v/<dotted name>; step and
  // hyper-parameters as attributes of <group>.
  void save(h5::File& f, const std::string& group) const;
  // Strict: every parameter's moments must be present with its shape.
  void load(const h5::File& f, const std::string& group);

  struct Moments {
    Tensor m, v;
  };
  const std::map<std::string, Moments>& state() const { return state_; }

 private:
  NamedTensors params_;
  AdamOptions opt_;
  int64_t step_ = 0;
  std::map<std::string, Moments> state_;
};

// Scales all gradients so their global L2 norm is at most max_norm (PyTorch's
// clip_grad_norm_: coefficient max_norm / (norm + 1e-6), applied only when < 1).
// Returns the norm before clipping; a non-finite norm is returned and nothing is scaled.
double clip_grad_norm(const NamedTensors& params, double max_norm);
// Global L2 norm of the gradients (parameters without a gradient count as zero).
double grad_norm(const NamedTensors& params);

struct LrSchedule {
  enum class Kind { Constant, Step, Cosine };
  Kind kind = Kind::Constant;
  double base_lr = 1e-4;
  int64_t warmup_steps = 0;   // linear ramp from 0 to base_lr (all kinds)
  int64_t step_size = 1000;   // Step: multiply by gamma every step_size steps
  double gamma = 0.1;
  int64_t total_steps = 1;    // Cosine: decays to min_lr at total_steps
  double min_lr = 0.0;
  // Learning rate for the update with 0-based index `step`.
  double at(int64_t step) const;
  static Kind parse_kind(const std::string& s);  // "constant" | "step" | "cosine"
};

}  // namespace diva::nn
