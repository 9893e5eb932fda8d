// bench_allreduce: the fixed-tree all-reduce of train/dist.h on its own, for the cost model
// of docs/DISTRIBUTED.md: the time to sum P floats over the ranks with the ranks in step
// (a barrier first), against the model's 2 (N-1)/N x 4P bytes / bandwidth + 2 log2(N)
// latency, and the bitwise agreement of every rank's result with the one-process tree.
//   mpirun -np 2 build/bench_allreduce [--floats 2074275] [--reps 20] [--gbps 5] [--latency-us 1]
// (2,074,275 floats: the quick and shipped configs' gradient; 23,034,000: the paper's.)
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "nn/rng.h"
#include "train/dist.h"

using namespace diva;

int main(int argc, char** argv) {
  int64_t floats = 2074275;
  int reps = 20;
  double gbps = 5, latency_us = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bench_allreduce: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--floats") floats = std::atoll(next());
    else if (a == "--reps") reps = std::atoi(next());
    else if (a == "--gbps") gbps = std::atof(next());
    else if (a == "--latency-us") latency_us = std::atof(next());
    else {
      std::printf("usage: mpirun -np N bench_allreduce [--floats P] [--reps R] [--gbps BW] [--latency-us L]\n");
      return a == "-h" || a == "--help" ? 0 : 2;
    }
  }
  train::dist::World world;
  const int N = world.size(), r = world.rank();
  // Rank r's vector, and every rank's, to form the one-process tree here for the check.
  auto vec = [&](int rank) {
    nn::Rng rng(uint64_t(100 + rank));
    std::vector<float> v(static_cast<size_t>(floats));
    for (float& x : v) x = float(rng.normal() * std::pow(10.0, rng.uniform(-3, 3)));
    return v;
  };
  const std::vector<float> mine = vec(r);
  train::dist::TreeSum tree(floats);
  for (int k = 0; k < N; ++k) tree.push(vec(k).data());
  const std::vector<float> want = tree.take();

  std::vector<double> times;
  std::vector<float> x;
  bool same = true;
  for (int rep = 0; rep < reps + 2; ++rep) {
    x = mine;
    world.barrier();
    const auto t0 = std::chrono::steady_clock::now();
    world.tree_allreduce(x.data(), floats);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (rep >= 2) times.push_back(dt);  // two warm-ups
    same = same && std::memcmp(x.data(), want.data(), size_t(floats) * sizeof(float)) == 0;
  }
  const int ok = world.max(same ? 0 : 1) == 0;
  std::sort(times.begin(), times.end());
  const double med = times[times.size() / 2];
  const double bytes = 2.0 * (N - 1) / N * 4.0 * double(floats);
  const double model = bytes / (gbps * 1e9) + 2.0 * std::log2(double(std::max(N, 1))) * latency_us * 1e-6;
  if (r == 0) {
    std::printf("bench_allreduce: %d ranks (%s), %lld floats (%.1f MB), %d reps\n", N,
                train::dist::World::library().c_str(), static_cast<long long>(floats), 4.0 * double(floats) / 1e6, reps);
    std::printf("  median %.2f ms (min %.2f, max %.2f): %.2f GB/s of the %.1f MB each rank sends\n", med * 1e3,
                times.front() * 1e3, times.back() * 1e3, bytes / med / 1e9, bytes / 1e6);
    std::printf("  cost model at %.1f GB/s and %.1f us latency: %.2f ms (measured / model %.2f)\n", gbps, latency_us,
                model * 1e3, med / std::max(model, 1e-12));
    std::printf("  every rank's sum is bitwise the one-process tree's: %s\n", ok ? "yes" : "NO");
  }
  return ok ? 0 : 1;
}
