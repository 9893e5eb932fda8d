// divatrain: training front end. Parsing and printing only; the work is library calls.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>

#include "nn/error.h"
#include "nn/gemm.h"
#include "train/copy_task.h"

namespace {

int run_demo(const diva::train::CopyTaskOptions& o) {
  std::printf("divatrain demo: 2-layer transformer + conv head learning a smoothed, delayed copy\n");
  std::printf("  (T=%ld, d=%ld, %ld heads, delay %ld, batch %ld, %ld steps; %s)\n", long(o.frames),
              long(o.width), long(o.heads), long(o.delay), long(o.batch), long(o.steps),
              diva::nn::blas_info().c_str());
  double first = 0;
  const int64_t every = std::max<int64_t>(1, o.steps / 20);
  auto losses = diva::train::train_copy_task(o, [&](int64_t step, double loss) {
    if (step == 0) first = loss;
    if (step % every == 0 || step + 1 == o.steps)
      std::printf("  step %5ld  loss %.6f  (%.1fx below the first step)\n", long(step), loss, first / loss);
  });
  double tail = 0;
  const size_t n = std::min<size_t>(10, losses.size());
  for (size_t i = losses.size() - n; i < losses.size(); ++i) tail += losses[i] / double(n);
  std::printf("loss fell %.0fx (first step %.5f, mean of the last %zu steps %.6f)\n", first / tail, first, n, tail);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"divatrain: train DivaTrack models"};
  app.require_subcommand(1);
  diva::train::CopyTaskOptions demo;
  CLI::App* d = app.add_subcommand("demo", "learning test of the autograd layer (seq2seq copy task)");
  d->add_option("--steps", demo.steps, "training steps")->check(CLI::PositiveNumber);
  d->add_option("--batch", demo.batch, "batch size")->check(CLI::PositiveNumber);
  d->add_option("--lr", demo.lr, "learning rate")->check(CLI::PositiveNumber);
  d->add_option("--seed", demo.seed, "random seed");
  d->add_option("--threads", demo.threads, "threads (0: OMP_NUM_THREADS or all cores; default 1, the model is tiny)")->check(CLI::NonNegativeNumber);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    if (d->parsed()) return run_demo(demo);
  } catch (const diva::Error& e) {
    std::fprintf(stderr, "divatrain: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
