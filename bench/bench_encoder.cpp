// bench_encoder: one TransformerEncoderLayer at the paper's shapes (d = 256, 8 heads,
// feed-forward 1024, dropout 0.1, post-norm, ReLU), timed the way bench/torch_twin.py times
// PyTorch's, so bench/run_encoder_vs_torch.sh can print the ratio.
//
//   train:  forward + backward at B = 256, T = 29 in training mode (dropout on), loss
//           sum(y * R) for a fixed random R, gradients for the input and every parameter.
//           Reports samples/s = B / median step time.
//   frame:  forward only at B = 1 in eval mode with no tape (per-frame inference latency),
//           median and p99.
//
// Run with OPENBLAS_CORETYPE unset (env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE), see
// bench/README.md. Output lines starting with "RESULT" are what the comparison script
// parses.
//
// Usage: bench_encoder [--threads 1,2] [--batch 256] [--steps 20] [--frames 2000]
//                      [--mode train,frame]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "nn/nn.h"
#include "nn/transformer.h"

using namespace diva;
using nn::Tensor;
using Clock = std::chrono::steady_clock;

namespace {

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, size_t(q * double(v.size() - 1) + 0.5));
  return v[i];
}

std::vector<int> parse_list(const char* s) {
  std::vector<int> v;
  for (const char* p = s; *p;) {
    v.push_back(std::atoi(p));
    while (*p && *p != ',') ++p;
    if (*p == ',') ++p;
  }
  return v;
}

// Sum of |gradient| over the parameters: printed so two runs can be compared by eye for
// determinism (same seed and thread count must give the same digits).
double grad_checksum(const nn::Module& m) {
  double s = 0;
  for (const Tensor& p : m.parameters()) {
    const Tensor g = p.grad();
    if (!g.defined()) continue;
    const float* pg = g.data<float>();
    for (int64_t i = 0; i < g.numel(); ++i) s += std::abs(double(pg[i]));
  }
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<int> threads = {1, 2};
  int64_t B = 256, T = 29;
  int steps = 20, frames = 2000;
  bool do_train = true, do_frame = true;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = parse_list(argv[++i]);
    else if (!std::strcmp(argv[i], "--batch") && i + 1 < argc) B = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--steps") && i + 1 < argc) steps = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--frames") && i + 1 < argc) frames = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--mode") && i + 1 < argc) {
      const std::string m = argv[++i];
      do_train = m.find("train") != std::string::npos;
      do_frame = m.find("frame") != std::string::npos;
    } else {
      std::fprintf(stderr,
                   "usage: %s [--threads 1,2] [--batch 256] [--steps 20] [--frames 2000] "
                   "[--mode train,frame]\n",
                   argv[0]);
      return 2;
    }
  }
  const int64_t E = 256;
  nn::Rng init(1);
  nn::EncoderLayerOptions o;
  o.dim = E;
  o.heads = 8;
  o.ff = 1024;
  o.dropout = 0.1;
  nn::TransformerEncoderLayer layer(o, init);

  for (int nt : threads) {
    nn::set_num_threads(nt);
    std::printf("== %d thread%s; BLAS: %s\n", nt, nt > 1 ? "s" : "", nn::blas_info().c_str());
    if (do_train) {
      layer.train();
      nn::Rng data(2), drop(3);
      Tensor x = nn::randn({B, T, E}, data);
      Tensor R = nn::randn({B, T, E}, data);
      x.set_requires_grad(true);
      std::vector<double> dt;
      double checksum = 0, cpu = 0;
      for (int s = 0; s < steps + 2; ++s) {  // two warm-up steps fill the tensor pool
        layer.zero_grad();
        x.zero_grad();
        const auto t0 = Clock::now();
        const std::clock_t c0 = std::clock();
        Tensor y = layer.forward(x, Tensor(), &drop);
        Tensor loss = nn::ops::sum(nn::ops::mul(y, R));
        nn::backward(loss);
        if (s >= 2) {
          dt.push_back(seconds_since(t0));
          cpu += double(std::clock() - c0) / CLOCKS_PER_SEC;
        }
        if (s == 2) checksum = grad_checksum(layer);
      }
      const double med = percentile(dt, 0.5);
      double wall = 0;
      for (double v : dt) wall += v;
      // CPU time over wall time x threads: well below 100% means other processes took the
      // cores and the figure is not trustworthy (spinning OpenMP threads count as busy).
      std::printf("train fwd+bwd B=%lld T=%lld: median %.2f ms/step (min %.2f, max %.2f) -> %.1f samples/s"
                  "  [cpu %.0f%%; grad checksum %.9g]\n",
                  (long long)B, (long long)T, med * 1e3, percentile(dt, 0) * 1e3, percentile(dt, 1) * 1e3,
                  double(B) / med, 100 * cpu / (wall * nt), checksum);
      std::printf("RESULT ours train threads=%d samples_per_s=%.3f ms_per_step=%.3f cpu_ms_per_step=%.3f\n", nt,
                  double(B) / med, med * 1e3, cpu / double(dt.size()) * 1e3);
    }
    if (do_frame) {
      layer.eval();
      nn::NoGrad ng;
      nn::Rng data(4);
      Tensor x = nn::randn({1, T, E}, data);
      std::vector<double> dt;
      for (int f = 0; f < frames + 50; ++f) {
        const auto t0 = Clock::now();
        Tensor y = layer.forward(x);
        if (f >= 50) dt.push_back(seconds_since(t0));
      }
      std::printf("frame fwd B=1 T=%lld: median %.1f us, p99 %.1f us\n", (long long)T,
                  percentile(dt, 0.5) * 1e6, percentile(dt, 0.99) * 1e6);
      std::printf("RESULT ours frame threads=%d median_us=%.2f p99_us=%.2f\n", nt, percentile(dt, 0.5) * 1e6,
                  percentile(dt, 0.99) * 1e6);
    }
  }
  return 0;
}
