// divatrain: training front end. Parsing and printing only; the work is library calls.
//   divatrain train --config configs/quick.toml [--data DIR] [--out DIR] [--resume [CKPT]] [--set key=value ...]
//   mpirun -np 4 divatrain train --config C --set train.chunk=32   (data parallel, docs/DISTRIBUTED.md)
//   divatrain calib --config configs/quick.toml
//   divatrain export CKPT model.onnx
//   divatrain demo
//   divatrain kernels [--names]
//   divatrain config-doc > docs/CONFIG.md
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>

#include "nn/error.h"
#include "nn/gemm.h"
#include "train/config_keys.h"
#include "train/copy_task.h"
#include "train/dist.h"
#include "train/html_report.h"
#include "train/onnx_file.h"
#include "train/trainer.h"

namespace {

using namespace diva;

int run_demo(const train::CopyTaskOptions& o) {
  std::printf("divatrain demo: 2-layer transformer + conv head learning a smoothed, delayed copy\n");
  std::printf("  (T=%ld, d=%ld, %ld heads, delay %ld, batch %ld, %ld steps; %s)\n", long(o.frames), long(o.width),
              long(o.heads), long(o.delay), long(o.batch), long(o.steps), nn::blas_info().c_str());
  double first = 0;
  const int64_t every = std::max<int64_t>(1, o.steps / 20);
  auto losses = train::train_copy_task(o, [&](int64_t step, double loss) {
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

train::TrainConfig load_config(const std::string& path, const std::vector<std::string>& sets, const std::string& data,
                               const std::string& out, int threads) {
  nn::Toml t = nn::Toml::load(path);
  for (const std::string& s : sets) t.set_from_string(s);
  if (!data.empty()) t.set_from_string("data.dir=\"" + data + "\"");
  if (!out.empty()) t.set_from_string("train.out_dir=\"" + out + "\"");
  if (threads > 0) t.set_from_string("train.threads=" + std::to_string(threads));
  return train::TrainConfig::from_toml(t);
}

int run_train(const train::TrainConfig& cfg, const std::string& resume, bool report, const train::dist::World& world) {
  train::install_stop_handlers();
  train::TrainerOptions opt;
  opt.resume = resume;
  opt.world = &world;
  if (world.rank() == 0)
    std::printf("divatrain: config '%s', %ld steps of batch %ld, output in %s\n", cfg.model.name.c_str(),
                long(cfg.train.steps), long(cfg.train.batch), cfg.train.out_dir.c_str());
  train::TrainSummary s = train::train_fmodel(cfg, opt);
  if (world.rank() != 0) return s.interrupted ? 130 : 0;  // rank 0 reports
  if (world.distributed())
    std::printf("data parallel: %d ranks; rank 0 spent %.2f s in collectives, %.2f s of it waited for (the rest "
                "overlapped the backward)\n",
                world.size(), s.comm_seconds, s.exposed_seconds);
  if (!s.peak_mb.empty()) {
    std::printf("data parallel: peak memory per rank:");
    for (double mb : s.peak_mb) std::printf(" %.0f", mb);
    std::printf(" MB\n");
  }
  if (!s.term_names.empty() && !s.first_terms.empty()) {
    std::printf("\nloss terms, first vs last log window:\n");
    for (size_t i = 0; i < s.term_names.size(); ++i)
      std::printf("  %-16s %12.5g -> %12.5g\n", s.term_names[i].c_str(), s.first_terms[i], s.last_terms[i]);
    std::printf("  %-16s %12.5g -> %12.5g\n", "total", s.first_terms.back(), s.last_terms.back());
  }
  if (s.has_val) {
    std::printf("\nvalidation (online protocol, ground-truth skeleton) at step %ld:\n", long(s.end_step));
    std::printf("  %-10s", "");
    for (const auto& [n, v] : s.val.named()) std::printf(" %8s", n.c_str());
    auto cell = [](double v) { std::printf(" %8s", train::format_metric(v).c_str()); };
    std::printf("\n  %-10s", cfg.model.net.arch == diva::model::Arch::DivaTrack ? "DivaTrack" : "baseline");
    for (const auto& [n, v] : s.val.named()) cell(v);
    std::printf("\n  %-10s", "mean pose");
    for (const auto& [n, v] : s.baseline.named()) cell(v);
    std::printf("\n  MJPE: %.2f cm vs the mean-pose baseline's %.2f cm (the baseline's error is %.2fx ours)\n",
                s.val.mjpe, s.baseline.mjpe, s.baseline.mjpe / std::max(s.val.mjpe, 1e-9));
  }
  std::printf("checkpoints: %s%s%s\n", s.last_checkpoint.c_str(), s.best_checkpoint.empty() ? "" : ", best: ",
              s.best_checkpoint.c_str());
  // A stopped run (Ctrl-C) ends now; its report is one divaeval --html away.
  if (report && !s.interrupted) std::printf("report: %s\n", train::write_run_report(cfg, s).c_str());
  return s.interrupted ? 130 : 0;
}

int run_calib(const train::TrainConfig& cfg) {
  train::CalibSummary s = train::train_calibration(cfg);
  std::printf("\ncalibration model: mean bone-length error on held-out subjects %.2f cm (Table 3 layout)\n",
              s.mean_error_cm);
  for (const std::string& n : s.joint_names) std::printf(" %8s", n.c_str());
  std::printf("\n");
  for (double e : s.bone_error_cm) std::printf(" %8.2f", e);
  std::printf("\ncheckpoint: %s\n", s.checkpoint.c_str());
  return 0;
}

// The kernel tables: which this binary has, which this CPU runs, which is in use.
int run_kernels(bool names_only) {
  const auto av = nn::kernels::available();
  if (names_only) {
    for (const nn::kernels::Kernels* k : av) std::printf("%s\n", k->name);
    return 0;
  }
  std::printf("in use: %s\n", nn::kernels::info().c_str());
  for (const nn::kernels::Kernels* k : nn::kernels::compiled()) {
    bool runs = false;
    for (const nn::kernels::Kernels* a : av) runs = runs || a == k;
    std::printf("  %-7s %-52s %s\n", k->name, k->describe, runs ? "runs on this CPU" : "not on this CPU");
  }
  std::printf("DIVA_KERNELS=<name> forces one.\n");
  return 0;
}

int run_export(const std::string& checkpoint, const std::string& out) {
  const train::OnnxFileSummary s = train::export_onnx_file(checkpoint, out);
  std::printf("wrote %s: ONNX opset %ld, %ld nodes, %.2f M weights, %.2f MB (config '%s', step %ld)\n", s.path.c_str(),
              long(s.opset), long(s.nodes), double(s.weights) / 1e6, double(s.bytes) / 1e6, s.config_name.c_str(),
              long(s.step));
  std::printf("  inputs:  x_proj, x_traj (batch, 29, 81); prev_lower_proj, prev_lower_traj (batch, 29, 72); "
              "traj_to_proj (batch, 3, 3)\n  outputs: full (batch, 207), contact (batch, 2); lower_proj, lower_traj "
              "(batch, 29, 72)\n  (docs/USER_GUIDE.md, \"Deploying through ONNX\")\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"divatrain: train DivaTrack models"};
  app.require_subcommand(1);
  std::string config = "configs/quick.toml", data, out, resume;
  std::vector<std::string> sets;
  int threads = 0;
  auto common = [&](CLI::App* c) {
    c->add_option("--config,-c", config, "TOML config (configs/paper.toml, quick.toml, ci.toml)")->check(CLI::ExistingFile);
    c->add_option("--data", data, "dataset folder with manifest.tsv (default: generate one)");
    c->add_option("--out", out, "output folder (default: train.out_dir)");
    c->add_option("--set", sets, "override a config key, e.g. --set train.steps=100");
    c->add_option("--threads", threads, "threads (default: train.threads, else all cores)")->check(CLI::NonNegativeNumber);
  };
  CLI::App* tr = app.add_subcommand("train", "train the F-Model end to end with Eq. 1");
  common(tr);
  tr->add_option("--resume", resume, "checkpoint to continue from (e.g. runs/quick/last.h5)")->check(CLI::ExistingFile);
  bool no_report = false;
  tr->add_flag("--no-report", no_report, "do not write out_dir/report.html (HTML report) at the end");
  CLI::App* ca = app.add_subcommand("calib", "train the calibration MLP (§3.3) and report bone-length errors");
  common(ca);
  CLI::App* da = app.add_subcommand("data", "generate the config's dataset when it is missing (what train does first)");
  common(da);
  std::string ex_ckpt, ex_out;
  CLI::App* ex = app.add_subcommand("export", "write a checkpoint's per-window network as an ONNX model (opset 17)");
  ex->add_option("checkpoint", ex_ckpt, "F-Model checkpoint (e.g. runs/quick/best.h5)")->required()->check(CLI::ExistingFile);
  ex->add_option("output", ex_out, "ONNX file to write (e.g. model.onnx)")->required();
  train::CopyTaskOptions demo;
  CLI::App* d = app.add_subcommand("demo", "learning test of the autograd layer (seq2seq copy task)");
  d->add_option("--steps", demo.steps, "training steps")->check(CLI::PositiveNumber);
  d->add_option("--batch", demo.batch, "batch size")->check(CLI::PositiveNumber);
  d->add_option("--lr", demo.lr, "learning rate")->check(CLI::PositiveNumber);
  d->add_option("--seed", demo.seed, "random seed");
  d->add_option("--threads", demo.threads, "threads (0: OMP_NUM_THREADS or all cores; default 1, the model is tiny)")
      ->check(CLI::NonNegativeNumber);
  bool names_only = false;
  CLI::App* ke = app.add_subcommand("kernels", "list the kernel tables (AVX-512, AVX2, NEON, scalar) and the one in use");
  ke->add_flag("--names", names_only, "only the names of the tables this CPU runs, best first");
  CLI::App* cd = app.add_subcommand("config-doc", "print docs/CONFIG.md: every config key, generated from the key table");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  // Training joins the MPI job when mpirun or srun started it. An error on one rank ends
  // every rank (World::abort), never leaving the others waiting.
  std::optional<train::dist::World> world;
  if (tr->parsed()) world.emplace();
  auto fail = [&](const char* what) {
    if (world && world->distributed()) world->abort(what);
    std::fprintf(stderr, "divatrain: error: %s\n", what);
    return 1;
  };
  try {
    if (d->parsed()) return run_demo(demo);
    if (ke->parsed()) return run_kernels(names_only);
    if (cd->parsed()) return std::fputs(train::config_doc().c_str(), stdout) < 0 ? 1 : 0;
    if (ex->parsed()) return run_export(ex_ckpt, ex_out);
    const train::TrainConfig cfg = load_config(config, sets, data, out, threads);
    if (tr->parsed()) return run_train(cfg, resume, !no_report, *world);
    if (ca->parsed()) return run_calib(cfg);
    if (da->parsed()) {
      const std::string dir = train::ensure_dataset(cfg.data, [](const std::string& l) { std::printf("%s\n", l.c_str()); });
      std::printf("dataset: %s\n", dir.c_str());
      return 0;
    }
  } catch (const std::exception& e) {  // diva::Error among them
    return fail(e.what());
  }
  return 0;
}
