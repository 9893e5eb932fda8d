// bench_train_step: one full training step of the F-Model at the paper configuration
// (DESIGN.md §5: d = 256, 8 heads, 3 layers, feed-forward 1024, dropout 0.1, latent 256,
// decoders 128 wide with k = 29), issue 4 item 7:
//   forward in training mode (transformer dropout, reparameterised z, 90 % dropout of the
//   previous lower body, 10 % contact flips), the 16 terms of Eq. 1 with the paper's
//   weights, backward, one Adam step (lr 1e-4), in float32 at B = 256, T = 29.
// The batch is synthetic and fixed (no data files): a data loader is not what is timed.
// bench/torch_fmodel.py --bench times PyTorch's twin (tools/fmodel_twin.py) the same way:
// warm-up steps, then the median step time; bench/run_train_step_vs_torch.sh prints both.
//
// Run with OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset (env -u OPENBLAS_CORETYPE
// -u OPENBLAS_L2_SIZE): this sandbox presets Haswell kernels, a user's shell sets nothing.
// Lines starting with "RESULT" are what the comparison script parses; peak_rss_mb is the
// process's peak resident set (run one thread count per process to get it per count).
//
// --kernels avx512,avx2 runs the steps on each kernel table named, in turn (default: the
// one chosen for this CPU).
//
// Usage: bench_train_step [--threads 1,2] [--batch 256] [--steps 3] [--warmup 1] [--kernels NAME,...]
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>
#include <tuple>
#include <vector>

#include "model/loss.h"
#include "model/networks.h"
#include "model/skeleton.h"
#include "nn/gemm.h"
#include "nn/nn.h"

using namespace diva;
using namespace diva::model;
using nn::Tensor;
using Clock = std::chrono::steady_clock;
namespace ops = nn::ops;

namespace {

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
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

double peak_rss_mb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return double(ru.ru_maxrss) / 1024.0;  // Linux reports KiB
}

Tensor bernoulli(const nn::Shape& s, nn::Rng& r, double p) {
  Tensor t = Tensor::zeros(s);
  float* d = t.data<float>();
  for (int64_t i = 0; i < t.numel(); ++i) d[i] = r.bernoulli(p) ? 1.f : 0.f;
  return t;
}

// A batch shaped like training data: random features and poses, 0/1 contacts, per-sample
// yaw between the two frames, the §3.5 noise (prev_drop 0.9, flips 0.1).
struct Batch {
  FModelInputs in;
  LossTargets t;
};

Batch synthetic_batch(const NetOptions& o, int64_t B, uint64_t seed) {
  const int64_t T = o.frames;
  nn::Rng r(seed);
  Batch b;
  b.t.upper_proj = nn::randn({B, T, kUpperDim}, r, nn::DType::F32, 0.5);
  b.t.lower_proj = nn::randn({B, T, kLowerDim}, r, nn::DType::F32, 0.5);
  b.t.upper_traj = nn::randn({B, T, kUpperDim}, r, nn::DType::F32, 0.5);
  b.t.lower_traj = nn::randn({B, T, kLowerDim}, r, nn::DType::F32, 0.5);
  b.t.contact = bernoulli({B, T, kContactDim}, r, 0.5);
  b.t.offsets = nn::randn({B, kNumSegments, 3}, r, nn::DType::F32, 0.2);
  for (auto [p, up, lo] : {std::tuple{&b.in.proj, b.t.upper_proj, b.t.lower_proj},
                           std::tuple{&b.in.traj, b.t.upper_traj, b.t.lower_traj}}) {
    p->x = nn::randn({B, T, kInputDim}, r);
    p->prev_lower = nn::randn({B, T, kLowerDim}, r, nn::DType::F32, 0.5);
    p->gt_lower = lo;
    p->gt_upper = up;
    p->gt_contact = b.t.contact;
    p->noise.eps = nn::randn({B, o.latent}, r);
    p->noise.prev_drop = 0.9;
    p->noise.prev_keep = bernoulli({B, T, kLowerDim}, r, 1.0 - p->noise.prev_drop);
    p->noise.flip = bernoulli({B, T, kContactDim}, r, 0.1);
  }
  b.in.traj_to_proj = Tensor::zeros({B, 3, 3});
  for (int64_t i = 0; i < B; ++i) {
    const double a = r.uniform(0, 2 * M_PI), c = std::cos(a), s = std::sin(a);
    const double R[9] = {c, 0, s, 0, 1, 0, -s, 0, c};
    for (int k = 0; k < 9; ++k) b.in.traj_to_proj.set(i * 9 + k, R[k]);
  }
  return b;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<int> threads = {1, 2};
  int64_t B = 256;
  int steps = 3, warmup = 1;
  std::vector<const nn::kernels::Kernels*> tables = {&nn::kernels::active()};
  const char* usage = "usage: %s [--threads 1,2] [--batch 256] [--steps 3] [--warmup 1] [--kernels avx512,avx2,...]\n";
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--help") || !std::strcmp(argv[i], "-h")) {
      std::printf(usage, argv[0]);
      return 0;
    }
    if (!std::strcmp(argv[i], "--kernels") && i + 1 < argc) {
      tables.clear();
      std::string names = argv[++i];
      for (size_t a = 0; a <= names.size();) {
        const size_t b = std::min(names.find(',', a), names.size());
        const std::string n = names.substr(a, b - a);
        a = b + 1;
        if (n.empty()) continue;
        const nn::kernels::Kernels* k = nn::kernels::find(n);
        if (!k) {
          std::fprintf(stderr, "%s: this CPU cannot run kernels '%s'\n", argv[0], n.c_str());
          return 2;
        }
        tables.push_back(k);
      }
    } else if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = parse_list(argv[++i]);
    else if (!std::strcmp(argv[i], "--batch") && i + 1 < argc) B = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--steps") && i + 1 < argc) steps = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--warmup") && i + 1 < argc) warmup = std::atoi(argv[++i]);
    else {
      std::fprintf(stderr, usage, argv[0]);
      return 2;
    }
  }
  if (B < 2 || steps < 1 || warmup < 0) {
    std::fprintf(stderr, "%s: need --batch >= 2 (BatchNorm), --steps >= 1, --warmup >= 0\n", argv[0]);
    return 2;
  }
  try {
    const NetOptions o;  // the paper configuration
    nn::Rng init(1);
    FModel model(o, init);
    model.train();
    nn::AdamOptions ao;
    ao.lr = 1e-4;
    nn::Adam opt(model.named_parameters(), ao);
    const Batch batch = synthetic_batch(o, B, 2);
    const LossWeights w;  // the paper's (§3.8)
    std::printf("F-Model paper config: %lld parameters, B=%lld T=%lld, float32\n", (long long)model.num_parameters(),
                (long long)B, (long long)o.frames);
    for (const nn::kernels::Kernels* kt : tables)
    for (int nt : threads) {
      nn::kernels::set_active(*kt);
      nn::set_num_threads(nt);
      std::printf("== %d thread%s; BLAS: %s\n", nt, nt > 1 ? "s" : "", nn::blas_info().c_str());
      nn::Rng drop(3);
      std::vector<double> dt;
      double cpu = 0;
      for (int s = 0; s < warmup + steps; ++s) {
        const auto t0 = Clock::now();
        const std::clock_t c0 = std::clock();
        opt.zero_grad();
        FModelOut out = model.forward(batch.in, &drop);
        LossTerms L = fmodel_loss(out, batch.t, w);
        nn::backward(L.total);
        opt.step();
        const double sec = seconds_since(t0), csec = double(std::clock() - c0) / CLOCKS_PER_SEC;
        std::printf("  step %d%s: %.3f s, loss %.6f\n", s, s < warmup ? " (warm-up)" : "", sec, L.total.item());
        std::fflush(stdout);
        if (!std::isfinite(L.total.item())) {
          std::fprintf(stderr, "bench_train_step: non-finite loss at step %d\n", s);
          return 1;
        }
        if (s >= warmup) {
          dt.push_back(sec);
          cpu += csec;
        }
      }
      const double med = median(dt);
      double wall = 0;
      for (double d : dt) wall += d;
      // Process CPU time over wall time x threads: well below 100 % means the cores were shared.
      const double share = 100 * cpu / (wall * nt);
      std::printf("train step B=%lld: median %.1f ms/step (min %.1f, max %.1f) -> %.2f samples/s, peak RSS %.0f MB"
                  " [cpu %.0f%%]\n",
                  (long long)B, med * 1e3, *std::min_element(dt.begin(), dt.end()) * 1e3,
                  *std::max_element(dt.begin(), dt.end()) * 1e3, double(B) / med, peak_rss_mb(), share);
      std::printf("RESULT ours train_step kernels=%s threads=%d samples_per_s=%.3f ms_per_step=%.1f peak_rss_mb=%.0f cpu_pct=%.0f\n",
                  kt->name, nt, double(B) / med, med * 1e3, peak_rss_mb(), share);
      std::fflush(stdout);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_train_step: %s\n", e.what());
    return 1;
  }
  return 0;
}
