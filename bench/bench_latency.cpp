// bench_latency: per-frame latency of diva::Tracker::push at batch 1 (DESIGN.md §9: at
// most 7.5 ms median at the paper configuration, at most half of PyTorch's). Everything
// a live frame costs is inside the timing: features from the tracker sample, the F-Model
// (both P-Models and the B-Model, z = 0), the reconstruction and the world transform.
//
// Models: the paper configuration (NetOptions defaults: d = 256, 8 heads, 3 layers, ff
// 1024, latent 256, decoders 128 / k = 29) and configs/quick.toml's model section, with
// untrained weights (timing does not depend on their values). Input: a generated clip
// replayed at 60 Hz, so every push runs the network once.
//
// Per thread setting it reports median, p99 and max over --frames pushes after --warmup,
// and the CPU share (process CPU time / (wall x threads): well below 100 % means the
// cores were busy with something else). "2s" is two threads with the P-Models run one
// after the other (threaded products only); "2" runs them concurrently.
//
// Run with OPENBLAS_CORETYPE unset: env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE
// bench/torch_latency.py times the PyTorch twin the same way.
//
// --small-gemm on,off times each setting with our per-frame product kernels (the packed
// weights of ops::linear and conv1d, nn::gemm's small route) and without them (every
// product through OpenBLAS), in this one process.
//
// --kernels avx512,avx2 times each setting on each kernel table named (default: the one
// chosen for this CPU; bench_gemm --help lists what the CPU runs).
//
// The settings (kernels x thread counts x small-gemm) each keep their own Tracker and take
// turns in --rounds blocks of frames, so a slow spell of this shared machine falls on all
// of them.
//
// Usage: bench_latency [--configs paper,quick] [--threads 1,2,2s] [--frames 3000] [--warmup 200]
//                      [--small-gemm on,off] [--kernels NAME,...] [--rounds 10]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "data/synth.h"
#include "model/model_file.h"
#include "model/networks.h"
#include "nn/checkpoint.h"
#include "nn/gemm.h"
#include "runtime/motion_io.h"
#include "runtime/tracker.h"
#include "train/config.h"

using namespace diva;
using Clock = std::chrono::steady_clock;

namespace {

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> v;
  size_t a = 0;
  while (a <= s.size()) {
    const size_t b = std::min(s.find(',', a), s.size());
    if (b > a) v.push_back(s.substr(a, b - a));
    a = b + 1;
  }
  return v;
}

double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, size_t(q * double(v.size() - 1) + 0.5))];
}

// An untrained checkpoint of the given architecture, written where the bench can load it.
std::string make_checkpoint(const std::string& name, const train::TrainConfig& cfg) {
  const std::string path = "/tmp/bench_latency_" + name + ".h5";
  nn::Rng rng(cfg.train.seed);
  model::FModel m(cfg.model.net, rng);
  nn::CheckpointInfo info;
  info.config = cfg.to_toml();
  nn::save_checkpoint(path, m, nullptr, info, [](h5::File& f) { model::write_training_meta(f, 60); });
  return path;
}

}  // namespace

int main(int argc, char** argv) {
  std::string configs = "paper,quick", threads = "1,2,2s", small = "on", kernel_names;
  int frames = 3000, warmup = 200, rounds = 10;
  const char* usage =
      "usage: bench_latency [--configs paper,quick] [--threads 1,2,2s] [--frames N] [--warmup N] "
      "[--small-gemm on,off] [--kernels avx512,avx2,...] [--rounds N]\n";
  // Every option takes a value; --help (or -h) prints the usage and runs nothing.
  for (int i = 1; i < argc; i += 2) {
    const std::string k = argv[i];
    if (k == "--help" || k == "-h") {
      std::printf("%s", usage);
      return 0;
    }
    const bool known = k == "--configs" || k == "--kernels" || k == "--threads" || k == "--frames" ||
                       k == "--warmup" || k == "--small-gemm" || k == "--rounds";
    if (!known || i + 1 >= argc) {
      std::fprintf(stderr, "bench_latency: %s %s\n%s", k.c_str(), known ? "needs a value" : "is not an option", usage);
      return 2;
    }
    const char* v = argv[i + 1];
    if (k == "--configs") configs = v;
    else if (k == "--kernels") kernel_names = v;
    else if (k == "--threads") threads = v;
    else if (k == "--frames") frames = std::atoi(v);
    else if (k == "--warmup") warmup = std::atoi(v);
    else if (k == "--small-gemm") small = v;
    else rounds = std::max(1, std::atoi(v));
  }
  if (frames < 1 || warmup < 0) {
    std::fprintf(stderr, "bench_latency: --frames must be >= 1 and --warmup >= 0\n%s", usage);
    return 2;
  }
  try {
    std::vector<const nn::kernels::Kernels*> tables;
    for (const std::string& n : split(kernel_names.empty() ? std::string(nn::kernels::active().name) : kernel_names)) {
      const nn::kernels::Kernels* k = nn::kernels::find(n);
      if (!k) {
        std::fprintf(stderr, "bench_latency: this CPU cannot run kernels '%s'\n", n.c_str());
        return 2;
      }
      tables.push_back(k);
    }
    nn::Rng srng(5);
    data::GenClipOptions go;
    go.seconds = double(frames + warmup) / 60.0 + 1.0;
    go.calibration = false;
    const data::Clip clip = data::generate_clip(data::sample_subject("bench", srng),
                                                {data::Category::Walk, data::Category::Jog, data::Category::Squat,
                                                 data::Category::TurnInPlace},
                                                9, go, "bench");
    const std::vector<TrackerFrame> input = runtime::frames_from_clip(clip);
    for (const std::string& cname : split(configs)) {
      train::TrainConfig cfg;  // the paper's defaults
      cfg.model.name = cname;
      if (cname == "quick") {
        cfg = train::TrainConfig::load(std::string(DIVA_BENCH_SOURCE_DIR) + "/configs/quick.toml");
      } else if (cname != "paper") {
        std::fprintf(stderr, "bench_latency: unknown config '%s' (paper, quick)\n", cname.c_str());
        return 2;
      }
      const std::string ckpt = make_checkpoint(cname, cfg);
      // Every (threads, small-gemm) setting has its own Tracker; the settings take turns,
      // `rounds` blocks of frames each, so a slow spell of the machine hits all of them
      // alike and their ratios stay fair.
      struct Setting {
        const nn::kernels::Kernels* kt;
        std::string ts, sg;
        std::unique_ptr<Tracker> tr;
        std::vector<double> dt;
        double cpu = 0, wall = 0;
        int pushed = 0;
      };
      std::vector<Setting> settings;
      for (const nn::kernels::Kernels* kt : tables)
      for (const std::string& ts : split(threads))
        for (const std::string& sg : split(small)) {
          if (sg != "on" && sg != "off") {
            std::fprintf(stderr, "bench_latency: --small-gemm takes on, off or on,off (got '%s')\n", sg.c_str());
            return 2;
          }
          TrackerOptions o;
          o.threads = std::atoi(ts.c_str());
          o.parallel_streams = ts.find('s') == std::string::npos;
          settings.push_back({kt, ts, sg, std::make_unique<Tracker>(Tracker::from_file(ckpt, o)), {}, 0, 0, 0});
          settings.back().dt.reserve(size_t(frames));
        }
      const int total = warmup + frames;
      for (int r = 0; r < rounds; ++r)
        for (Setting& st : settings) {
          nn::kernels::set_active(*st.kt);
          nn::set_small_gemm_enabled(st.sg == "on");
          const int end = total * (r + 1) / rounds;
          for (; st.pushed < end; ++st.pushed) {
            const int i = st.pushed;
            const TrackerFrame& f = input[size_t(i) % input.size()];
            const std::clock_t c0 = std::clock();
            const Clock::time_point t0 = Clock::now();
            const TrackerPose& p = st.tr->push(f);
            const double s = std::chrono::duration<double>(Clock::now() - t0).count();
            if (p.ticks != 1 || (p.status & ~uint32_t(kWarmingUp)) != 0) {
              std::fprintf(stderr, "bench_latency: push %d did not run the network once (status %u)\n", i, p.status);
              return 1;
            }
            if (i >= warmup) {
              st.dt.push_back(s);
              st.wall += s;
              st.cpu += double(std::clock() - c0) / CLOCKS_PER_SEC;
            }
          }
        }
      for (Setting& st : settings) {
        nn::kernels::set_active(*st.kt);
        nn::set_small_gemm_enabled(st.sg == "on");
        const TrackerInfo info = st.tr->info();
        const std::vector<double>& dt = st.dt;
        const double med = percentile(dt, 0.5), p99 = percentile(dt, 0.99), mx = *std::max_element(dt.begin(), dt.end());
        const int nt = std::max(1, std::atoi(st.ts.c_str()));
        std::printf("%-5s %-6s d=%-3lld %lld params, threads %-2s small-gemm %-3s: median %.3f ms, p99 %.3f ms, max %.3f ms over %d pushes "
                    "[cpu %.0f%%] (%s)\n",
                    cname.c_str(), st.kt->name, static_cast<long long>(info.dim), static_cast<long long>(info.parameters), st.ts.c_str(),
                    st.sg.c_str(), med * 1e3, p99 * 1e3, mx * 1e3, frames, 100 * st.cpu / (st.wall * nt), nn::blas_info().c_str());
        std::printf("RESULT ours latency config=%s kernels=%s threads=%s small_gemm=%s median_ms=%.3f p99_ms=%.3f max_ms=%.3f cpu_pct=%.0f\n",
                    cname.c_str(), st.kt->name, st.ts.c_str(), st.sg.c_str(), med * 1e3, p99 * 1e3, mx * 1e3,
                    100 * st.cpu / (st.wall * nt));
        std::fflush(stdout);
      }
      std::remove(ckpt.c_str());
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_latency: %s\n", e.what());
    return 1;
  }
}
