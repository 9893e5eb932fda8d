#include "train/trainer.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sys/resource.h>

#include "data/online.h"
#include "model/networks.h"
#include "nn/checkpoint.h"
#include "nn/gemm.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/reduce.h"
#include "nn/ops/shape.h"
#include "nn/tape.h"
#include "train/checkpoints.h"
#include "train/data_source.h"
#include "train/evaluate.h"
#include "model/model_file.h"
#include "train/train_log.h"
#include "train/train_step.h"
#include "train/validation.h"

namespace diva::train {

namespace fs = std::filesystem;
using nn::Tensor;

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_stop_signal(int) { g_stop.store(true); }

void print_line(const std::string& s) { std::printf("%s\n", s.c_str()), std::fflush(stdout); }

}  // namespace

void rollout_prev_lower(model::FModel& net, const data::WindowDataset& ds, data::Batch& batch,
                        const std::vector<int64_t>& chosen, const TrainConfig& cfg, nn::Rng& noise) {
  const int64_t T = data::kWindow, L = data::kLowerDim, n = int64_t(chosen.size());
  const int k = cfg.cvae.prev_rollout_windows;
  // The latest prediction of each chosen window's rollout; has: there is one.
  std::vector<data::LowerFeedback> prev(static_cast<size_t>(n));
  std::vector<char> has(static_cast<size_t>(n), 0);
  nn::NoGrad no_grad;
  net.eval();
  data::WindowInputs win;
  for (int r = k; r >= 1; --r) {  // window start - r
    std::vector<int64_t> act;
    for (int64_t c = 0; c < n; ++c)
      if (batch.start[size_t(chosen[size_t(c)])] - r >= 0) act.push_back(c);
    if (act.empty()) continue;
    const int64_t A = int64_t(act.size());
    win.resize(A);
    for (int64_t a = 0; a < A; ++a) {
      const int64_t c = act[size_t(a)], i = chosen[size_t(c)];
      // The first window of the rollout has no history.
      win.set(a, ds.table(batch.clip[size_t(i)]), batch.start[size_t(i)] - r, ds.options().features,
              has[size_t(c)] ? &prev[size_t(c)] : nullptr);
    }
    const model::FModelInputs in =
        win.model_inputs(cfg.model.use_contacts, cfg.cvae.sample_z ? &noise : nullptr, cfg.model.net.latent);
    model::FModelOut out;
    net.forward_streams(in, nullptr, out);
    for (int64_t a = 0; a < A; ++a) {
      const int64_t c = act[size_t(a)];
      prev[size_t(c)].keep(out.proj.lower.defined() ? out.proj.lower.data<float>() + a * T * L : nullptr,
                           out.traj.lower.defined() ? out.traj.lower.data<float>() + a * T * L : nullptr,
                           win.frames[size_t(a)]);
      has[size_t(c)] = 1;
    }
  }
  float* dst[2] = {batch.y_prev_lower_proj.data<float>(), batch.y_prev_lower_traj.data<float>()};
  for (int64_t c = 0; c < n; ++c) {
    const int64_t i = chosen[size_t(c)];
    const data::WindowFrames& to = batch.frames[size_t(i)];
    const data::LowerFeedback& p = prev[size_t(c)];
    const std::vector<float>* src[2] = {&p.proj, &p.traj};
    const data::RefFrame* from[2] = {&p.frames.proj, &p.frames.traj};
    const data::RefFrame* into[2] = {&to.proj, &to.traj};
    for (int s = 0; s < 2; ++s) {
      if (!has[size_t(c)] || src[s]->empty()) {  // the clip's first window: no history, as online
        std::fill_n(dst[s] + i * T * L, T * L, 0.f);
        continue;
      }
      data::reexpress_lower(src[s]->data(), *from[s], *into[s], dst[s] + i * T * L, int(T));
    }
  }
}

void install_stop_handlers() {
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
}
void request_stop() { g_stop.store(true); }
bool stop_requested() { return g_stop.load(); }

namespace {

// Threads per process: train.threads, or (0) the cores shared by the ranks of this node.
int threads_per_rank(const TrainConfig& cfg, const dist::World& world) {
  if (cfg.train.threads > 0 || !world.distributed()) return cfg.train.threads;
  return std::max(1, nn::num_threads() / std::max(1, world.local_size()));
}

}  // namespace

// The parts in order: data, model and noise stream, the step (with Adam), where the run
// starts, then the checkpoint policy, the logs and the validation; each step is run, logged,
// validated and checkpointed as they say. In a data-parallel run every rank has all of
// them but the outputs: rank 0 alone makes the data, logs, validates and checkpoints.
TrainSummary train_fmodel(const TrainConfig& cfg, const TrainerOptions& opt) {
  const dist::World& world = opt.world ? *opt.world : dist::World::alone();
  const bool lead = world.rank() == 0, chunked = cfg.train.chunk > 0;
  const LogFn log = !lead ? LogFn([](const std::string&) {}) : opt.log ? opt.log : LogFn(print_line);
  g_stop.store(false);
  cfg.validate();
  nn::set_num_threads(threads_per_rank(cfg, world));
  TrainSummary sum;
  if (world.distributed()) (void)ChunkShare::of(cfg, world);  // a clear error before any work
  if (lead) {
    fs::create_directories(cfg.train.out_dir);
    remove_stale_saves({last_checkpoint_path(cfg), best_checkpoint_path(cfg)}, log);
    ensure_dataset(cfg.data, log);  // generated once, by rank 0
  }
  world.barrier();
  DataSource data(cfg, log, lead, world);
  sum.data_dir = data.dir();

  nn::Rng init_rng(cfg.train.seed);
  model::FModel net(cfg.model.net, init_rng);
  nn::Rng noise(cfg.train.seed + 101);
  TrainStep stepper(net, data.windows(), cfg, noise, last_checkpoint_path(cfg));
  RunStart start;
  if (!opt.resume.empty()) {
    start = resume_run(opt.resume, cfg, net, stepper.adam(), noise);
    log("resume: " + opt.resume + " at step " + std::to_string(start.step));
  } else {
    start.mean_pose = data.normalise(net, world);
  }
  log("model: " + nn::blas_info() + "\n" + net.summary(2));
  if (world.distributed())
    log("data parallel: " + std::to_string(world.size()) + " ranks (" + dist::World::library() + "), " +
        std::to_string(nn::num_threads()) + " threads each, " + std::to_string(cfg.train.batch / cfg.train.chunk) +
        " chunks of " + std::to_string(cfg.train.chunk) + " windows per batch, " +
        (cfg.train.bucket_mb > 0 && world.can_overlap()
             ? "gradients reduced in buckets of " + format_number("%g", cfg.train.bucket_mb) + " MB during the backward"
             : std::string("gradients reduced after the backward")));
  data.start_at(start.step);
  CheckpointPolicy checkpoints(cfg, net, stepper.adam(), noise, start, data.windows().fps());
  std::optional<TrainLog> tlog;
  if (lead) tlog.emplace(cfg, start.step, start.seconds, log, opt.progress);
  const ValidationHook validation(cfg, data.val_clips(), start.mean_pose);

  data::Batch batch;
  Tensor offsets;
  DataSource::Draw draw;
  const ChunkFill fill = [&](int64_t first, int64_t n, data::Batch& b, Tensor& off) -> const data::WindowDataset& {
    return data.fill(draw, first, n, b, off);
  };
  int64_t step = sum.start_step = start.step;
  net.train();
  while (step < cfg.train.steps) {
    bool stop = g_stop.load() || (opt.stop_after >= 0 && step - sum.start_step >= opt.stop_after);
    if (world.distributed()) stop = world.max(stop ? 1 : 0) != 0;  // a signal to any rank stops them all
    if (stop) {
      sum.interrupted = true;
      break;
    }
    StepResult r;
    if (chunked) {
      draw = data.draw();
      r = stepper.run_chunked(fill, step, world);
    } else {
      data.next(batch, offsets);
      r = stepper.run(batch, offsets, step);
    }
    ++step;
    sum.losses.push_back(r.total);
    sum.comm_seconds += r.comm_seconds;
    sum.exposed_seconds += r.exposed_seconds;
    if (!lead) continue;
    tlog->step(step, r);
    if (validation.due(step)) {
      const Validation v = validation.run(net);
      tlog->exclude(v.seconds);
      tlog->validation(step, v.val, v.baseline);
      sum.has_val = true;
      sum.val = v.val;
      sum.baseline = v.baseline;
      if (checkpoints.after_validation(step, v.val.mjpe, tlog->seconds())) {
        sum.best_val = v.val;
        sum.best_checkpoint = checkpoints.best_path();
      }
    }
    if (checkpoints.after_step(step, tlog->seconds())) sum.last_checkpoint = checkpoints.last_path();
  }
  if (sum.interrupted && lead) {
    checkpoints.write_last(step, tlog->seconds());
    sum.last_checkpoint = checkpoints.last_path();
    log("stopped at step " + std::to_string(step) + "; checkpoint written: " + sum.last_checkpoint +
        " (continue with --resume " + sum.last_checkpoint + ")");
  }
  world.barrier();  // the checkpoint is complete before any rank returns
  if (world.distributed()) {
    rusage ru{};
    getrusage(RUSAGE_SELF, &ru);
    const double mb = double(ru.ru_maxrss) / 1024.0;  // Linux: kB
    sum.peak_mb = world.allgather(&mb, 1);
  }
  if (lead) {
    sum.term_names = tlog->term_names();
    sum.first_terms = tlog->first_terms();
    sum.last_terms = tlog->last_terms();
  }
  sum.end_step = step;
  return sum;
}

CalibSummary train_calibration(const TrainConfig& cfg, const TrainerOptions& opt) {
  const LogFn log = opt.log ? opt.log : print_line;
  cfg.validate();
  nn::set_num_threads(cfg.train.threads);
  CalibSummary sum;
  fs::create_directories(cfg.train.out_dir);
  remove_stale_saves({cfg.train.out_dir + "/calib.h5"}, log);
  const std::string dir = ensure_dataset(cfg.data, log);
  std::vector<data::Clip> train = data::load_split(dir, "train");
  std::vector<data::Clip> test = data::load_split(dir, "test");
  auto with_calib = [](const std::vector<data::Clip>& v) {
    std::vector<const data::Clip*> out;
    for (const data::Clip& c : v)
      if (c.has_calibration()) out.push_back(&c);
    return out;
  };
  const auto tr = with_calib(train), te = with_calib(test);
  DIVA_CHECK(!tr.empty(), dir, ": no training clip carries calibration poses");
  DIVA_CHECK(!te.empty(), dir, ": no test clip carries calibration poses");
  data::CalibrationBatch all = data::calibration_batch(tr);
  data::CalibrationBatch test_b = data::calibration_batch(te);
  log("calib: " + std::to_string(all.x.size(0)) + " training sessions, " + std::to_string(test_b.x.size(0)) +
      " test sessions");
  nn::Rng rng(cfg.train.seed + 21);
  model::CalibModel m(cfg.model.calib_hidden, rng);
  nn::AdamOptions ao;
  ao.lr = cfg.calib.lr;
  nn::Adam adam(m.named_parameters(), ao);
  // Seeded epochs over the sessions, as the F-Model's windows (data::EpochSampler), and
  // the rate of calib.lr_schedule().
  const int64_t N = all.x.size(0);
  data::EpochSampler sessions(N, std::min<int64_t>(cfg.calib.batch, N), cfg.train.seed + 23);
  const nn::LrSchedule sched = cfg.calib.lr_schedule();
  for (int64_t step = 0; step < cfg.calib.steps; ++step) {
    const data::EpochSampler::Draw d = sessions.next();
    const std::vector<int64_t> idx(d.indices, d.indices + d.count);
    Tensor x = nn::ops::index_select(all.x, 0, idx), y = nn::ops::index_select(all.y, 0, idx);
    adam.zero_grad();
    // L_cal = ||y - y_hat||_2 (§3.3), averaged over the batch.
    Tensor diff = nn::ops::sub(m.forward(x), y);
    Tensor loss = nn::ops::mean(nn::ops::sqrt(nn::ops::add_scalar(nn::ops::sum(nn::ops::square(diff), {1, 2}), 1e-12)));
    nn::backward(loss);
    adam.set_lr(sched.at(step));
    adam.step();
    sum.losses.push_back(loss.item());
    if ((step + 1) % std::max<int64_t>(1, cfg.calib.steps / 10) == 0)
      log("calib step " + std::to_string(step + 1) + "/" + std::to_string(cfg.calib.steps) + " | loss " +
          format_number("%.5f", loss.item()) + " m");
  }
  // Bone-length error per joint group on the held-out subjects (Table 3).
  nn::NoGrad ng;
  m.eval();
  Tensor pred = m.forward(test_b.x);
  const std::vector<std::pair<std::string, std::vector<int>>> groups = {
      {"Chest", {model::L5}}, {"Chest2", {model::L3}}, {"Chest3", {model::T12}}, {"Chest4", {model::T8}},
      {"Neck", {model::Neck}}, {"Head", {model::Head}}, {"Collar", {model::RightShoulder, model::LeftShoulder}},
      {"Shoulder", {model::RightUpperArm, model::LeftUpperArm}}, {"Elbow", {model::RightForeArm, model::LeftForeArm}},
      {"Wrist", {model::RightHand, model::LeftHand}}, {"Hip", {model::RightUpperLeg, model::LeftUpperLeg}},
      {"Knee", {model::RightLowerLeg, model::LeftLowerLeg}}, {"Ankle", {model::RightFoot, model::LeftFoot}},
      {"Toe", {model::RightToe, model::LeftToe}}};
  const int64_t Nt = pred.size(0);
  double all_err = 0;
  int64_t all_n = 0;
  for (const auto& [name, segs] : groups) {
    double e = 0;
    int64_t n = 0;
    for (int64_t i = 0; i < Nt; ++i)
      for (int s : segs) {
        double lp = 0, lg = 0;
        for (int k = 0; k < 3; ++k) {
          const double a = pred.get((i * 22 + (s - 1)) * 3 + k), b = test_b.y.get((i * 22 + (s - 1)) * 3 + k);
          lp += a * a;
          lg += b * b;
        }
        e += std::abs(std::sqrt(lp) - std::sqrt(lg)) * 100.0;
        ++n;
      }
    sum.joint_names.push_back(name);
    sum.bone_error_cm.push_back(e / double(n));
    all_err += e;
    all_n += n;
  }
  sum.mean_error_cm = all_err / double(std::max<int64_t>(all_n, 1));
  fs::create_directories(cfg.train.out_dir);
  sum.checkpoint = cfg.train.out_dir + "/calib.h5";
  nn::CheckpointInfo info;
  info.step = cfg.calib.steps;
  info.config = cfg.to_toml();
  nn::save_checkpoint(sum.checkpoint, m, &adam, info, [](h5::File& f) { model::write_calib_meta(f); });
  return sum;
}

}  // namespace diva::train
