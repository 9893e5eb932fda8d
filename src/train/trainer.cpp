#include "train/trainer.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "data/online.h"
#include "data/synth.h"
#include "data/windows.h"
#include "model/loss.h"
#include "model/networks.h"
#include "nn/checkpoint.h"
#include "nn/gemm.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/reduce.h"
#include "nn/ops/shape.h"
#include "nn/tape.h"
#include "train/evaluate.h"
#include "train/model_io.h"

namespace diva::train {

namespace fs = std::filesystem;
using nn::Tensor;

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_stop_signal(int) { g_stop.store(true); }

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::string duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const int64_t t = int64_t(s + 0.5);
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ldh%02ldm", long(t / 3600), long(t / 60 % 60));
  else std::snprintf(buf, sizeof buf, "%ldm%02lds", long(t / 60), long(t % 60));
  return buf;
}

// A 0/1 mask with P(1) = p.
Tensor bernoulli_mask(const nn::Shape& s, double p, nn::Rng& rng) {
  Tensor m = Tensor::empty(s);
  float* d = m.data<float>();
  for (int64_t i = 0; i < m.numel(); ++i) d[i] = rng.uniform() < p ? 1.f : 0.f;
  return m;
}

Tensor to_tensor(const std::vector<float>& v, const nn::Shape& s) { return Tensor::from_vector(v, s); }

// Keeps the CSV rows of steps before `step` (a resumed run rewrites what came after).
void truncate_csv(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::string header, line, kept;
  std::getline(in, header);
  kept = header + "\n";
  while (std::getline(in, line)) {
    const int64_t s = std::atoll(line.c_str());
    if (s < step) kept += line + "\n";
  }
  in.close();
  std::ofstream(path, std::ios::trunc) << kept;
}

// A run killed while saving leaves "<checkpoint>.tmp.<pid>" (h5::write_atomically): the
// next start of the same run removes it, and says so.
void remove_stale_saves(const std::vector<std::string>& outputs, const std::function<void(const std::string&)>& log) {
  for (const std::string& p : outputs)
    for (const std::string& r : h5::remove_stale_temporaries(p))
      log("removed " + r + " (a temporary file left by an interrupted save)");
}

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
        win.model_inputs(cfg.cvae.use_contacts, cfg.cvae.sample_z ? &noise : nullptr, cfg.net.latent);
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

std::string ensure_dataset(const DataConfig& d, const std::function<void(const std::string&)>& log) {
  if (!d.dir.empty()) {
    DIVA_CHECK(fs::exists(d.dir + "/manifest.tsv"), "data.dir '", d.dir,
               "': no manifest.tsv (convert recordings with divadata convert, or generate with divadata gen)");
    return d.dir;
  }
  const std::string dir = d.gen_dir;
  data::GenOptions g;
  g.seed = d.gen_seed;
  g.subjects = d.gen_subjects;
  g.test_subjects = d.gen_test_subjects;
  g.val_subjects = d.gen_val_subjects;
  g.hours = d.gen_hours;
  g.clip_seconds = d.gen_clip_seconds;
  if (fs::exists(dir + "/manifest.tsv")) {
    if (!fs::exists(dir + "/generator.txt")) {
      log("data: using generated dataset " + dir + " (it predates generator.txt: its generation options are not checked)");
      return dir;
    }
    const std::vector<std::string> diff = data::generator_mismatches(dir, g);
    if (!diff.empty()) {
      std::string msg;
      for (const std::string& s : diff) msg += "\n  " + s;
      DIVA_FAIL("data.gen_dir '", dir, "' holds a dataset generated with other options than this config's data.gen_*:",
                msg, "\nDelete the folder to regenerate it, or point data.gen_dir elsewhere.");
    }
    log("data: using generated dataset " + dir);
    return dir;
  }
  log("data: generating " + fmt("%.2f", d.gen_hours) + " h of synthetic Xsens motion, " +
      std::to_string(d.gen_subjects) + " subjects, into " + dir);
  data::GenSummary s = data::generate_dataset(dir, g);
  log("data: " + std::to_string(s.clips.size()) + " clips, " + fmt("%.0f", s.seconds_of_motion) + " s of motion in " +
      fmt("%.1f", s.wall_seconds) + " s");
  return dir;
}

TrainSummary train_fmodel(const TrainConfig& cfg, const TrainerOptions& opt) {
  auto log = opt.log ? opt.log : [](const std::string& s) { std::printf("%s\n", s.c_str()), std::fflush(stdout); };
  g_stop.store(false);
  cfg.validate();
  nn::set_num_threads(cfg.train.threads);
  TrainSummary sum;
  const std::string out = cfg.train.out_dir;
  fs::create_directories(out);
  remove_stale_saves({out + "/last.h5", out + "/best.h5"}, log);
  sum.data_dir = ensure_dataset(cfg.data, log);

  // Data.
  std::vector<data::Clip> train_clips = data::load_split(sum.data_dir, "train");
  std::vector<data::Clip> val_clips;
  try {
    val_clips = data::load_split(sum.data_dir, "val");
  } catch (const Error&) {
    log("data: no validation split; validation is skipped");
  }
  data::WindowOptions wo;
  wo.stride = cfg.data.stride;
  wo.features = cfg.data.features();
  wo.augment = cfg.augment;
  data::WindowDataset ds(train_clips, wo);
  if (cfg.augment.any()) log("data: augmenting the tracker input per window: " + cfg.augment.describe());
  DIVA_CHECK(ds.size() >= cfg.train.batch, "training set has ", ds.size(), " windows, fewer than one batch of ",
             cfg.train.batch);
  log("data: " + std::to_string(train_clips.size()) + " training clips, " + std::to_string(ds.size()) +
      " windows; " + std::to_string(val_clips.size()) + " validation clips");

  // Model, optimizer, RNG streams.
  nn::Rng init_rng(cfg.train.seed);
  model::FModel net(cfg.net, init_rng);
  nn::AdamOptions ao;
  ao.lr = cfg.optim.lr;
  ao.weight_decay = cfg.optim.weight_decay;
  ao.decoupled = cfg.optim.optimizer == "adamw";
  nn::Adam adam(net.named_parameters(), ao);
  nn::Rng noise(cfg.train.seed + 101);
  std::vector<float> mean_pose;
  int64_t step = 0;
  double best_mjpe = INFINITY;
  double seconds_before = 0;  // training seconds of the run before this process (resumed)
  double train_seconds = 0;   // up to the latest step, validation excluded

  if (!opt.resume.empty()) {
    h5::File f = h5::File::open(opt.resume);
    nn::CheckpointInfo info = nn::load_checkpoint(f, net, &adam);
    DIVA_CHECK(info.has_rng, opt.resume, ": checkpoint has no RNG state; it cannot resume a run");
    noise.set_state(info.rng_state);
    step = info.step;
    mean_pose = f.read<float>("train/mean_pose", {data::kFullDim});
    best_mjpe = f.attr_double("train", "best_mjpe");  // inf before the first validation
    DIVA_CHECK(!std::isnan(best_mjpe) && best_mjpe >= 0, opt.resume, ": attribute train/best_mjpe = ", best_mjpe,
               ", expected a validation MJPE (cm) or inf");
    if (f.has_attr("train", "seconds")) seconds_before = f.attr_double("train", "seconds");
    DIVA_CHECK(std::isfinite(seconds_before) && seconds_before >= 0, opt.resume, ": attribute train/seconds = ",
               seconds_before, ", expected the run's training seconds so far (>= 0)");
    // The config that matters for the trajectory must agree.
    TrainConfig stored = TrainConfig::from_toml(Toml::parse(info.config, opt.resume + " (stored config)"));
    DIVA_CHECK(stored.net.dim == cfg.net.dim && stored.net.layers == cfg.net.layers &&
                   stored.train.seed == cfg.train.seed && stored.train.batch == cfg.train.batch &&
                   stored.net.arch == cfg.net.arch && stored.net.blend == cfg.net.blend &&
                   stored.net.streams == cfg.net.streams && stored.data.accel == cfg.data.accel &&
                   stored.data.traj_fallback == cfg.data.traj_fallback,
               opt.resume, ": checkpoint was written by a run with a different model, seed, batch size, "
               "architecture, B-Model form, streams, acceleration source or R_traj fallback");
    log("resume: " + opt.resume + " at step " + std::to_string(step));
  } else {
    data::NormStats ns = ds.compute_stats(cfg.data.norm_windows, cfg.train.seed + 3);
    net.set_normalization(to_tensor(ns.mean_proj, {81}), to_tensor(ns.std_proj, {81}), to_tensor(ns.mean_traj, {81}),
                          to_tensor(ns.std_traj, {81}));
    mean_pose = mean_last_frame_pose(train_clips, cfg.data.norm_windows, cfg.train.seed + 5);
  }
  log("model: " + nn::blas_info() + "\n" + net.summary(2));

  data::BatchSampler sampler(ds, cfg.train.batch, cfg.train.seed + 7);
  sampler.skip(step);

  const std::string last_path = out + "/last.h5", best_path = out + "/best.h5";
  auto save = [&](const std::string& path, int64_t at) {
    nn::CheckpointInfo info;
    info.step = at;
    info.has_rng = true;
    info.rng_state = noise.state();
    info.config = cfg.to_toml();
    nn::save_checkpoint(path, net, &adam, info, [&](h5::File& f) {
      f.write("train/mean_pose", mean_pose.data(), {data::kFullDim});
      f.set_attr("train", "best_mjpe", best_mjpe);
      f.set_attr("train", "seconds", train_seconds);
      write_training_meta(f, ds.fps());
    });
  };

  // Logs.
  const std::string train_csv = out + "/train_log.csv", val_csv = out + "/val_log.csv";
  if (step > 0) {
    truncate_csv(train_csv, step);
    truncate_csv(val_csv, step + 1);
  }
  std::ofstream tlog(train_csv, step > 0 ? std::ios::app : std::ios::trunc);
  std::ofstream vlog(val_csv, step > 0 ? std::ios::app : std::ios::trunc);
  bool header_written = step > 0 && fs::file_size(train_csv) > 0;
  if (step == 0 || fs::file_size(val_csv) == 0) {
    vlog << "step";
    for (const char* who : {"blend", "baseline"})
      for (const auto& [n, v] : Metrics{}.named()) vlog << "," << who << "_" << n;
    vlog << "\n";
  }

  // Validation: the online protocol on the first val_clips validation clips.
  std::vector<const data::Clip*> val_set;
  for (int i = 0; i < int(val_clips.size()) && i < cfg.eval.val_clips; ++i) val_set.push_back(&val_clips[size_t(i)]);
  auto validate = [&](int64_t at) {
    if (val_set.empty()) return;
    OnlineOptions oo;
    oo.max_frames = cfg.eval.val_max_frames;
    oo.sample_z = cfg.cvae.sample_z;
    oo.seed = cfg.train.seed + 11;
    oo.mean_pose = mean_pose;
    oo.use_contacts = cfg.cvae.use_contacts;
    oo.features = cfg.data.features();
    OnlineResult r = evaluate_online(net, val_set, oo);
    net.train();
    sum.has_val = true;
    sum.val = r.blend.result();
    sum.baseline = r.baseline.result();
    vlog << at;
    for (const Metrics* m : {&sum.val, &sum.baseline})
      for (const auto& [n, v] : m->named()) vlog << "," << v;
    vlog << "\n" << std::flush;
    std::string line = "val  step " + std::to_string(at) + ":";
    for (const auto& [n, v] : sum.val.named())
      if (n != "JitterGT") line += " " + n + " " + format_metric(v);
    line += " | mean-pose baseline MJPE " + fmt("%.2f", sum.baseline.mjpe) + " cm (" +
            fmt("%.1f", sum.baseline.mjpe / std::max(sum.val.mjpe, 1e-9)) + "x ours)";
    log(line);
    if (sum.val.mjpe < best_mjpe) {
      best_mjpe = sum.val.mjpe;
      sum.best_val = sum.val;
      save(best_path, at);
      sum.best_checkpoint = best_path;
    }
  };

  nn::LrSchedule sched = cfg.optim.schedule;
  sched.base_lr = cfg.optim.lr;
  sched.total_steps = cfg.train.steps;
  const int64_t B = cfg.train.batch, T = cfg.net.frames, latent = cfg.net.latent;
  DIVA_CHECK(T == data::kWindow, "model.frames = ", T, " but the data layer makes windows of ", data::kWindow, " frames");
  data::Batch batch;
  Tensor offsets = Tensor::empty({B, model::kNumSegments, 3});
  sum.start_step = step;
  net.train();
  const bool tty = opt.progress && isatty(STDOUT_FILENO);
  auto t_start = std::chrono::steady_clock::now();
  double val_seconds = 0;  // spent in validation, not counted as training time
  std::vector<double> window_sum;
  int64_t window_n = 0;
  const bool log_header_needed = !header_written;
  bool csv_header = !log_header_needed;

  while (step < cfg.train.steps) {
    if (g_stop.load() || (opt.stop_after >= 0 && step - sum.start_step >= opt.stop_after)) {
      sum.interrupted = true;
      break;
    }
    sampler.next(batch);
    for (int64_t i = 0; i < B; ++i) {
      const model::Offsets& o = train_clips[size_t(batch.clip[size_t(i)])].offsets;
      float* d = offsets.data<float>() + i * model::kNumSegments * 3;
      for (int j = 0; j < model::kNumSegments; ++j)
        for (int k = 0; k < 3; ++k) d[j * 3 + k] = float(o(j, k));
    }
    model::FModelInputs in;
    model::LossTargets tg;
    auto stream = [&](model::PModelInputs& p, const Tensor& x, const Tensor& y, const Tensor& prev) {
      p.x = x;
      p.prev_lower = prev;
      p.gt_upper = nn::ops::slice(y, 2, 0, model::kUpperDim);
      p.gt_lower = nn::ops::slice(y, 2, model::kUpperDim, model::kFullDim);
      p.gt_contact = batch.contacts;
      p.upper_source = cfg.cvae.upper_source;
      p.contact_source = cfg.cvae.contact_source;
      p.use_contacts = cfg.cvae.use_contacts;
      p.noise.eps = nn::randn({B, latent}, noise);
      const bool per_sample = cfg.cvae.prev_dropout_mode == "sample";
      p.noise.prev_drop = per_sample ? 0.0 : cfg.cvae.prev_dropout;  // a sample-level keep is not rescaled
      if (cfg.cvae.prev_dropout > 0)
        p.noise.prev_keep = bernoulli_mask(per_sample ? nn::Shape{B, 1, 1} : nn::Shape{B, T, model::kLowerDim},
                                           1.0 - cfg.cvae.prev_dropout, noise);
      if (cfg.cvae.contact_flip > 0) p.noise.flip = bernoulli_mask({B, T, 2}, cfg.cvae.contact_flip, noise);
    };
    stream(in.proj, batch.x_proj, batch.y_proj, batch.y_prev_lower_proj);
    stream(in.traj, batch.x_traj, batch.y_traj, batch.y_prev_lower_traj);
    in.traj_to_proj = batch.traj_to_proj;
    in.x_world = batch.x_world;
    in.proj_to_world = batch.proj_to_world;
    const double p_roll = cfg.cvae.rollout_prob(step);
    if (p_roll > 0) {
      std::vector<int64_t> chosen;
      for (int64_t i = 0; i < B; ++i)
        if (noise.uniform() < p_roll) chosen.push_back(i);
      if (!chosen.empty()) rollout_prev_lower(net, ds, batch, chosen, cfg, noise);
      net.train();
    }
    tg.proj_to_world = batch.proj_to_world;
    tg.upper_proj = in.proj.gt_upper;
    tg.lower_proj = in.proj.gt_lower;
    tg.upper_traj = in.traj.gt_upper;
    tg.lower_traj = in.traj.gt_lower;
    tg.contact = batch.contacts;
    tg.offsets = offsets;

    adam.zero_grad();
    model::FModelOut fo = net.forward(in, &noise);
    auto diverged = [&](const std::string& what, double x) {
      nn::Tape::current().clear();
      DIVA_FAIL("step ", step, ": ", what, " is ", x, "; training stopped. The last good checkpoint is kept",
                fs::exists(last_path) ? ": " + last_path : std::string(" (none written yet)"));
    };
    // Outputs first: a non-finite probability would otherwise fail inside the BCE check.
    for (const auto& [term, t] : {std::pair{"contact_proj", fo.proj.contact}, {"contact_traj", fo.traj.contact},
                                  {"contact_blend", fo.contact}, {"full", fo.full}, {"upper_proj", fo.proj.upper},
                                  {"upper_traj", fo.traj.upper}, {"lower_proj", fo.proj.lower},
                                  {"lower_traj", fo.traj.lower}}) {
      if (!t.defined()) continue;  // the baseline has no P-Model outputs or contacts
      const float* d = t.data<float>();
      for (int64_t i = 0; i < t.numel(); ++i)
        if (!std::isfinite(d[i])) diverged(std::string("the network output feeding loss term '") + term + "'", d[i]);
    }
    model::LossTerms L = model::fmodel_loss(fo, tg, cfg.loss);
    for (const auto& [n, v] : L.terms) {
      const double x = v.item();
      if (!std::isfinite(x)) diverged("loss term '" + n + "'", x);
    }
    nn::backward(L.total);
    const auto named = net.named_parameters();
    const double gnorm = cfg.optim.clip_grad > 0 ? nn::clip_grad_norm(named, cfg.optim.clip_grad) : nn::grad_norm(named);
    if (!std::isfinite(gnorm)) {
      std::string bad = "?";
      for (const auto& [n, p] : named)
        if (p.grad().defined() && !std::isfinite(nn::grad_norm({{n, p}}))) {
          bad = n;
          break;
        }
      DIVA_FAIL("step ", step, ": gradient is not finite (first at parameter '", bad, "'); training stopped. The last "
                "good checkpoint is kept", fs::exists(last_path) ? ": " + last_path : std::string(" (none written yet)"));
    }
    const double lr = sched.at(step);
    adam.set_lr(lr);
    adam.step();
    ++step;

    // Logging.
    const double total = L.total.item();
    sum.losses.push_back(total);
    if (!csv_header) {
      tlog << "step,lr,total";
      for (const auto& [n, v] : L.terms) tlog << "," << n;
      tlog << ",grad_norm,seconds\n";
      csv_header = true;
    }
    if (sum.term_names.empty())
      for (const auto& [n, v] : L.terms) sum.term_names.push_back(n);
    tlog << step << "," << lr << "," << total;
    if (window_sum.empty()) window_sum.assign(L.terms.size() + 1, 0.0);
    for (size_t i = 0; i < L.terms.size(); ++i) {
      const double v = L.terms[i].second.item();
      tlog << "," << v;
      window_sum[i] += v;
    }
    window_sum.back() += total;
    ++window_n;
    // seconds: the run's training wall-clock up to this step (validation excluded; a resumed
    // run continues the count); scripts/ablations.sh derives equal wall-clock budgets from it.
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count() - val_seconds;
    train_seconds = seconds_before + secs;
    tlog << "," << gnorm << "," << train_seconds << "\n";
    const double sps = double(step - sum.start_step) / std::max(secs, 1e-9);
    const std::string progress = "step " + std::to_string(step) + "/" + std::to_string(cfg.train.steps) + " | loss " +
                                 fmt("%.4f", total) + " | " + fmt("%.2f", sps) + " steps/s | " +
                                 fmt("%.0f", sps * double(B)) + " samples/s | ETA " +
                                 duration(double(cfg.train.steps - step) / std::max(sps, 1e-9));
    if (tty) std::printf("\r%s\033[K", progress.c_str()), std::fflush(stdout);
    if (step % cfg.train.log_every == 0 || step == cfg.train.steps) {
      if (tty) std::printf("\n");
      std::vector<double> means(window_sum.size());
      for (size_t i = 0; i < means.size(); ++i) means[i] = window_sum[i] / double(window_n);
      if (sum.first_terms.empty()) sum.first_terms = means;
      sum.last_terms = means;
      std::string line = progress + "\n  terms (mean of " + std::to_string(window_n) + " steps):";
      for (size_t i = 0; i < L.terms.size(); ++i) line += " " + L.terms[i].first + "=" + fmt("%.4g", means[i]);
      log(line);
      tlog.flush();
      std::fill(window_sum.begin(), window_sum.end(), 0.0);
      window_n = 0;
    }
    if (step % cfg.train.val_every == 0 || step == cfg.train.steps) {
      const auto v0 = std::chrono::steady_clock::now();
      validate(step);
      val_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - v0).count();
    }
    if (step % cfg.train.checkpoint_every == 0 || step == cfg.train.steps) {
      save(last_path, step);
      sum.last_checkpoint = last_path;
    }
  }
  if (sum.interrupted) {
    save(last_path, step);
    sum.last_checkpoint = last_path;
    log("stopped at step " + std::to_string(step) + "; checkpoint written: " + last_path +
        " (continue with --resume " + last_path + ")");
  }
  if (!sum.first_terms.empty() && sum.last_terms.empty()) sum.last_terms = sum.first_terms;
  sum.end_step = step;
  return sum;
}

CalibSummary train_calibration(const TrainConfig& cfg, const TrainerOptions& opt) {
  auto log = opt.log ? opt.log : [](const std::string& s) { std::printf("%s\n", s.c_str()), std::fflush(stdout); };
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
  model::CalibModel m(cfg.calib.hidden, rng);
  nn::AdamOptions ao;
  ao.lr = cfg.calib.lr;
  nn::Adam adam(m.named_parameters(), ao);
  const int64_t N = all.x.size(0), Bc = std::min<int64_t>(cfg.calib.batch, N);
  std::vector<int64_t> order(static_cast<size_t>(N));
  for (int64_t i = 0; i < N; ++i) order[size_t(i)] = i;
  int64_t pos = N;
  for (int64_t step = 0; step < cfg.calib.steps; ++step) {
    std::vector<int64_t> idx;
    for (int64_t k = 0; k < Bc; ++k) {
      if (pos >= N) {  // a fresh seeded permutation per epoch
        for (int64_t i = N - 1; i > 0; --i) std::swap(order[size_t(i)], order[size_t(rng.randint(i + 1))]);
        pos = 0;
      }
      idx.push_back(order[size_t(pos++)]);
    }
    Tensor x = nn::ops::index_select(all.x, 0, idx), y = nn::ops::index_select(all.y, 0, idx);
    adam.zero_grad();
    // L_cal = ||y - y_hat||_2 (§3.3), averaged over the batch.
    Tensor diff = nn::ops::sub(m.forward(x), y);
    Tensor loss = nn::ops::mean(nn::ops::sqrt(nn::ops::add_scalar(nn::ops::sum(nn::ops::square(diff), {1, 2}), 1e-12)));
    nn::backward(loss);
    adam.set_lr(cfg.calib.lr * 0.5 * (1 + std::cos(M_PI * double(step) / double(cfg.calib.steps))));
    adam.step();
    sum.losses.push_back(loss.item());
    if ((step + 1) % std::max<int64_t>(1, cfg.calib.steps / 10) == 0)
      log("calib step " + std::to_string(step + 1) + "/" + std::to_string(cfg.calib.steps) + " | loss " +
          fmt("%.5f", loss.item()) + " m");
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
  nn::save_checkpoint(sum.checkpoint, m, &adam, info, [](h5::File& f) { write_calib_meta(f); });
  return sum;
}

}  // namespace diva::train
