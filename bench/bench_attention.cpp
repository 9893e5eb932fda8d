// bench_attention: the fused scaled dot-product attention (ops::attention) against its
// composite of primitives (ops::attention_reference) at the paper's shapes: qkv (256, 29,
// 768), 8 heads of 32, dropout 0.1 on the weights; forward alone and forward + backward.
//
// Usage: bench_attention [--threads 1,2] [--reps 15]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <vector>

#include "nn/nn.h"
#include "nn/ops/attention.h"

using namespace diva;
using nn::Tensor;
using Clock = std::chrono::steady_clock;

namespace {

double median_ms(const std::function<void()>& f, int reps) {
  f();
  f();
  std::vector<double> t;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = Clock::now();
    f();
    t.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<int> threads = {1, 2};
  int reps = 15;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) {
      threads.clear();
      for (const char* p = argv[++i]; *p;) {
        threads.push_back(std::atoi(p));
        while (*p && *p != ',') ++p;
        if (*p == ',') ++p;
      }
    } else if (!std::strcmp(argv[i], "--reps") && i + 1 < argc) {
      reps = std::atoi(argv[++i]);
    } else {
      std::fprintf(stderr, "usage: %s [--threads 1,2] [--reps 15]\n", argv[0]);
      return 2;
    }
  }
  const int64_t B = 256, T = 29, E = 256, H = 8;
  const double p = 0.1;
  nn::Rng data(1);
  Tensor qkv = nn::randn({B, T, 3 * E}, data);
  Tensor R = nn::randn({B, T, E}, data);
  qkv.set_requires_grad(true);
  using Fn = Tensor (*)(const Tensor&, int64_t, const Tensor&, double, nn::Rng*);
  const struct {
    const char* name;
    Fn f;
  } impls[] = {{"fused", &nn::ops::attention}, {"composite", &nn::ops::attention_reference}};
  for (int nt : threads) {
    nn::set_num_threads(nt);
    std::printf("== %d thread%s, qkv (%lld, %lld, %lld), %lld heads, dropout %.1f\n", nt, nt > 1 ? "s" : "",
                (long long)B, (long long)T, (long long)(3 * E), (long long)H, p);
    for (const auto& im : impls) {
      nn::Rng rng(2);
      const double fwd = median_ms(
          [&] {
            nn::NoGrad ng;
            im.f(qkv, H, Tensor(), p, &rng);
          },
          reps);
      const double both = median_ms(
          [&] {
            qkv.zero_grad();
            Tensor y = im.f(qkv, H, Tensor(), p, &rng);
            nn::backward(nn::ops::sum(nn::ops::mul(y, R)));
          },
          reps);
      std::printf("%-10s forward %7.2f ms   forward+backward (incl. loss) %7.2f ms\n", im.name, fwd, both);
    }
  }
  return 0;
}
