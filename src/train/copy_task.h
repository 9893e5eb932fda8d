#pragma once
// The learning test of the autograd layer: a 2-layer transformer encoder with a temporal
// conv head learns a smoothed, delayed copy of a noisy input signal (sequence to
// sequence). It exercises every piece a DivaTrack network uses — Linear, positional
// encoding, attention, LayerNorm, Conv1d, MSE, Adam — on a task that must be learned.
#include <cstdint>
#include <functional>
#include <vector>

namespace diva::train {

struct CopyTaskOptions {
  int64_t steps = 400;
  int64_t batch = 32;
  int64_t frames = 32;    // T
  int64_t width = 32;     // d
  int64_t heads = 4;
  int64_t layers = 2;
  int64_t delay = 3;      // target[t] = smooth(x)[t - delay]
  int64_t smooth = 5;     // moving-average width
  double noise = 0.3;     // input noise std, relative to a unit-variance signal
  double lr = 3e-3;
  uint64_t seed = 1;
  int threads = 1;        // the model is tiny: one thread is fastest (0: leave as is)
};

// Trains from scratch and returns the training loss of every step. on_step (optional) is
// called after each step with (step, loss).
std::vector<double> train_copy_task(const CopyTaskOptions& opt,
                                    const std::function<void(int64_t, double)>& on_step = nullptr);

}  // namespace diva::train
