// Windows per second of the batcher (DESIGN.md §7: data must never starve training; the
// goal is >= 20 000 windows/s on 2 cores). Generates a few minutes of synthetic motion in
// memory, then times WindowDataset::fill for shuffled batches of 256 in both frames with
// every target. Usage: bench_windows [minutes=10] [batches=200]
#include <chrono>
#include <cstdio>
#include <cstdlib>

#include <omp.h>

#include "data/synth.h"
#include "data/windows.h"

using namespace diva::data;

int main(int argc, char** argv) {
  const double minutes = argc > 1 ? std::atof(argv[1]) : 10.0;
  const int batches = argc > 2 ? std::atoi(argv[2]) : 200;
  std::vector<Clip> clips;
  diva::nn::Rng rng(1);
  const int n = std::max(1, int(minutes));
  GenClipOptions opt;
  opt.seconds = 60;
  auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < n; ++i) {
    const Subject s = sample_subject("s" + std::to_string(i), rng);
    std::vector<Category> plan;
    for (int k = 0; k < 9; ++k) plan.push_back(Category((i * 9 + k) % kNumCategories));
    clips.push_back(generate_clip(s, plan, uint64_t(i + 1), opt, "b" + std::to_string(i)));
  }
  const double gen_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  WindowDataset ds(clips);
  BatchSampler sampler(ds, 256, 7);
  Batch b;
  sampler.next(b);  // warm-up: allocates the batch tensors
  t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < batches; ++i) sampler.next(b);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("threads %d, %zu clips (%.0f min, generated in %.2f s), %lld windows\n", omp_get_max_threads(),
              clips.size(), minutes, gen_s, static_cast<long long>(ds.size()));
  std::printf("batch 256, both frames + all targets: %.0f windows/s (%.2f ms per batch)\n", batches * 256.0 / s,
              1e3 * s / batches);
  return 0;
}
