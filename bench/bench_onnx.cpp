// bench_onnx: the ONNX export (`divatrain export`) under ONNX Runtime next to our runtime,
// per window at batch 1, on the same machine, the same thread count, in alternating turns.
//
// Ours is diva::Tracker::push (features, both P-Models, the B-Model's newest frame,
// reconstruction: bench_latency's figure); ONNX Runtime's is InferenceSession.run of the
// exported network alone on the same windows, in onnxruntime-node (tools/web/onnx_run.mjs,
// intraOpNumThreads = threads, sequential execution, all graph optimisations), timed in
// Node around the call. Each round runs --windows pushes of ours, then spawns Node to time
// every window once more with ONNX Runtime; the medians of each round and over all rounds
// are printed with their ratio.
//
// Models: the paper configuration with untrained weights (timing does not depend on their
// values) and, when given, a checkpoint (--checkpoint models/divatrack.h5).
//
// Usage: bench_onnx [--threads 1,2] [--windows 300] [--rounds 5] [--checkpoint PATH]
//        (needs Node.js and tools/web/install.sh; set DIVA_NODE to pick a node binary)
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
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
#include "train/onnx_file.h"

using namespace diva;
using Clock = std::chrono::steady_clock;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

std::string run_capture(const std::string& cmd, int& status) {
  std::string out;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) {
    status = -1;
    return out;
  }
  char buf[512];
  while (fgets(buf, sizeof buf, p)) out += buf;
  const int st = pclose(p);
  status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return out;
}

double json_number(const std::string& s, const std::string& key) {
  const size_t k = s.find("\"" + key + "\":");
  if (k == std::string::npos) return -1;
  return std::atof(s.c_str() + k + key.size() + 3);
}

}  // namespace

int main(int argc, char** argv) {
  std::string threads = "1,2", checkpoint;
  int windows = 300, rounds = 5;
  const char* usage = "usage: bench_onnx [--threads 1,2] [--windows N] [--rounds N] [--checkpoint PATH]\n";
  // Every option takes a value; --help (or -h) prints the usage and runs nothing.
  for (int i = 1; i < argc; i += 2) {
    const std::string k = argv[i];
    if (k == "--help" || k == "-h") {
      std::printf("%s", usage);
      return 0;
    }
    const bool known = k == "--threads" || k == "--windows" || k == "--rounds" || k == "--checkpoint";
    if (!known || i + 1 >= argc) {
      std::fprintf(stderr, "bench_onnx: %s %s\n%s", k.c_str(), known ? "needs a value" : "is not an option", usage);
      return 2;
    }
    const char* v = argv[i + 1];
    if (k == "--threads") threads = v;
    else if (k == "--windows") windows = std::max(10, std::atoi(v));
    else if (k == "--rounds") rounds = std::max(1, std::atoi(v));
    else checkpoint = v;
  }
  const char* env = std::getenv("DIVA_NODE");
  const std::string node = env && *env ? env : "node";
  const std::string runner = std::string(DIVA_BENCH_SOURCE_DIR) + "/tools/web/onnx_run.mjs";
  try {
    const std::filesystem::path dir = std::filesystem::temp_directory_path() / "bench_onnx";
    std::filesystem::create_directories(dir);
    std::vector<std::pair<std::string, std::string>> models;  // (label, checkpoint)
    {
      train::TrainConfig cfg;  // the paper's defaults
      cfg.model.name = "paper";
      nn::Rng rng(cfg.train.seed);
      model::FModel m(cfg.model.net, rng);
      nn::CheckpointInfo info;
      info.config = cfg.to_toml();
      const std::string p = (dir / "paper_untrained.h5").string();
      nn::save_checkpoint(p, m, nullptr, info, [](h5::File& f) { model::write_training_meta(f, 60); });
      models.emplace_back("paper (untrained)", p);
    }
    if (!checkpoint.empty()) models.emplace_back(checkpoint, checkpoint);

    nn::Rng srng(5);
    data::GenClipOptions go;
    go.seconds = double(windows + 120) / 60.0;
    go.calibration = false;
    const data::Clip clip = data::generate_clip(
        data::sample_subject("bench", srng),
        {data::Category::Walk, data::Category::Jog, data::Category::Squat, data::Category::TurnInPlace}, 9, go, "bench");
    const std::vector<TrackerFrame> input = runtime::frames_from_clip(clip);

    for (const auto& [label, ckpt] : models) {
      const std::string onnx = (dir / "model.onnx").string();
      const train::OnnxFileSummary s = train::export_onnx_file(ckpt, onnx);
      std::printf("%s: %s, %.2f MB, %ld nodes, opset %ld\n", label.c_str(), onnx.c_str(), double(s.bytes) / 1e6,
                  long(s.nodes), long(s.opset));
      size_t comma = 0;
      for (size_t a = 0; a <= threads.size(); a = comma + 1) {
        comma = std::min(threads.find(',', a), threads.size());
        const int nt = std::atoi(threads.substr(a, comma - a).c_str());
        if (nt < 1) continue;
        // Every round replays the same frames on a fresh Tracker: 60 warm-up pushes (the
        // window then holds real frames), then `windows` timed ones, whose network
        // windows (kept by an untimed pass first) are the case ONNX Runtime runs.
        TrackerOptions o;
        o.threads = nt;
        {
          TrackerOptions k = o;
          k.keep_window = true;
          Tracker tr = Tracker::from_file(ckpt, k);
          std::vector<NetworkWindow> cw;
          for (size_t at = 0; at < 60 + size_t(windows); ++at) {
            tr.push(input[at]);
            if (at >= 60) cw.push_back(*tr.last_window());
          }
          runtime::write_network_windows((dir / "case").string(), cw);
        }
        std::vector<double> ours_all, ort_all;
        for (int r = 0; r < rounds; ++r) {
          Tracker tr = Tracker::from_file(ckpt, o);
          for (size_t at = 0; at < 60; ++at) tr.push(input[at]);
          std::vector<double> ours;
          for (size_t at = 60; at < 60 + size_t(windows); ++at) {
            const Clock::time_point t0 = Clock::now();
            const TrackerPose& p = tr.push(input[at]);
            ours.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
            if (p.ticks != 1 || p.status != 0) throw Error("bench_onnx: a push did not run the network once");
          }
          int st = 0;
          const std::string out = run_capture(node + " " + runner + " " + onnx + " " + (dir / "case").string() +
                                                  " --threads " + std::to_string(nt) + " --time 1 2>&1",
                                              st);
          const double ort = json_number(out, "ort_ms_median");
          if (st != 0 || ort < 0) throw Error("bench_onnx: onnx_run.mjs failed: " + out);
          ours_all.insert(ours_all.end(), ours.begin(), ours.end());
          ort_all.push_back(ort);
          std::printf("  threads %d round %d: ours median %.3f ms, ONNX Runtime median %.3f ms\n", nt, r + 1,
                      median(ours), ort);
          std::fflush(stdout);
        }
        const double mo = median(ours_all), mr = median(ort_all);
        std::printf("RESULT onnx model=\"%s\" threads=%d ours_median_ms=%.3f ort_median_ms=%.3f ort_over_ours=%.2f (%s)\n",
                    label.c_str(), nt, mo, mr, mr / mo, nn::blas_info().c_str());
      }
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_onnx: %s\n", e.what());
    return 1;
  }
}
