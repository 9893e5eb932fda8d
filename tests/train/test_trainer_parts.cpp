// The trainer's parts alone (data source, train step, logger, checkpoint policy,
// validation hook, the schedules), and train_fmodel as their composition: the composed loop
// gives bit for bit what the parts give step by step.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <sys/wait.h>
#include <unistd.h>

#include "nn/checkpoint.h"
#include "nn/gemm.h"
#include "nn/tape.h"
#include "train/checkpoints.h"
#include "train/data_source.h"
#include "train/evaluate.h"
#include "model/model_file.h"
#include "train/train_log.h"
#include "train/train_step.h"
#include "train/trainer.h"
#include "train/validation.h"
#include "support/helpers.h"
#include "train_helpers.h"

using diva::test::ci_config;
using diva::test::error_of;
using diva::test::tmp_dir;

using namespace diva;
using namespace diva::train;
namespace fs = std::filesystem;

namespace {

const LogFn quiet = [](const std::string&) {};

bool bitwise_equal(const nn::Tensor& a, const nn::Tensor& b) {
  return a.shape() == b.shape() && std::memcmp(a.data<float>(), b.data<float>(), size_t(a.numel()) * 4) == 0;
}

bool same_state(const model::FModel& a, const model::FModel& b) {
  const auto sa = a.state(), sb = b.state();
  if (sa.size() != sb.size()) return false;
  for (size_t i = 0; i < sa.size(); ++i)
    if (sa[i].first != sb[i].first || !bitwise_equal(sa[i].second, sb[i].second)) return false;
  return true;
}

std::vector<std::string> lines_of(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> v;
  for (std::string l; std::getline(in, l);) v.push_back(l);
  return v;
}

int64_t step_of(const std::string& checkpoint) { return model::load_fmodel(checkpoint).step; }

}  // namespace

TEST_CASE("parts: the data source is deterministic for a seed, and resumes its order", "[trainer][parts]") {
  TrainConfig cfg = ci_config(tmp_dir("parts_data"));
  cfg.augment.pos_noise = 0.01;  // augmentation is the source's too: seeded per batch
  DataSource a(cfg, quiet), b(cfg, quiet);
  TrainConfig other = cfg;
  other.train.seed = 2;
  DataSource c(other, quiet);
  data::Batch ba, bb, bc;
  nn::Tensor off, off_b, off_c;
  std::vector<data::Batch> walked;
  for (int k = 0; k < 5; ++k) {
    a.next(ba, off), b.next(bb, off_b), c.next(bc, off_c);
    CHECK(ba.start == bb.start);
    CHECK(ba.clip == bb.clip);
    CHECK(bitwise_equal(ba.x_proj, bb.x_proj));
    CHECK(bitwise_equal(ba.x_traj, bb.x_traj));
    CHECK(ba.start != bc.start);
    walked.push_back(ba);
    walked.back().x_proj = ba.x_proj.clone();
  }
  // The batches are the windows of data::EpochSampler's order with the source's seed.
  data::EpochSampler order(a.windows().size(), cfg.train.batch, cfg.train.seed + 7);
  const data::EpochSampler::Draw d = order.next();
  for (int64_t i = 0; i < d.count; ++i) {
    CHECK(walked[0].clip[size_t(i)] == a.windows().window(d.indices[i]).clip);
    CHECK(walked[0].start[size_t(i)] == a.windows().window(d.indices[i]).start);
  }
  // A resumed run's source at step 3 gives the batch of step 3, augmented alike.
  DataSource r(cfg, quiet);
  r.start_at(3);
  data::Batch br;
  r.next(br, off_b);
  CHECK(br.start == walked[3].start);
  CHECK(bitwise_equal(br.x_proj, walked[3].x_proj));
  // The skeleton of each window is its clip's.
  REQUIRE(off.shape() == nn::Shape({cfg.train.batch, model::kNumSegments, 3}));
  for (int64_t i = 0; i < ba.size; ++i) {
    const model::Offsets& o = a.train_clips()[size_t(ba.clip[size_t(i)])].offsets;
    for (int j = 0; j < model::kNumSegments; ++j)
      for (int k = 0; k < 3; ++k) CHECK(off.get((i * model::kNumSegments + j) * 3 + k) == float(o(j, k)));
  }
  // Normalisation and the mean pose are the same for the same seed.
  nn::Rng r1(1), r2(1);
  model::FModel n1(cfg.model.net, r1), n2(cfg.model.net, r2);
  const std::vector<float> pose = a.normalise(n1);
  CHECK(b.normalise(n2) == pose);
  CHECK(same_state(n1, n2));
  CHECK(pose.size() == size_t(data::kFullDim));
  CHECK(pose == mean_last_frame_pose(a.train_clips(), cfg.data.norm_windows, cfg.train.seed + 5));
  CHECK(a.val_clips().size() == 1);
}

TEST_CASE("parts: a train step lowers the loss on a fixed batch: its inputs, lr and draws", "[trainer][parts]") {
  TrainConfig cfg = ci_config(tmp_dir("parts_step"));
  cfg.optim.schedule.kind = nn::LrSchedule::Kind::Cosine;
  cfg.optim.schedule.warmup_steps = 3;
  cfg.train.steps = 40;
  DataSource data(cfg, quiet);
  nn::Rng init(cfg.train.seed);
  model::FModel net(cfg.model.net, init);
  data.normalise(net);
  nn::Rng noise(7);
  TrainStep step(net, data.windows(), cfg, noise, cfg.train.out_dir + "/last.h5");
  data::Batch b;
  nn::Tensor off;
  data.next(b, off);

  // The inputs: the batch's tensors, ground truth split into upper and lower body, noise
  // drawn from the stream in a fixed order (the same state gives the same draws).
  nn::Rng n1(3), n2(3);
  const model::FModelInputs i1 = training_inputs(b, cfg, n1), i2 = training_inputs(b, cfg, n2);
  CHECK(bitwise_equal(i1.proj.noise.eps, i2.proj.noise.eps));
  CHECK(bitwise_equal(i1.traj.noise.prev_keep, i2.traj.noise.prev_keep));
  CHECK(!bitwise_equal(i1.proj.noise.eps, i1.traj.noise.eps));
  CHECK(n1.state() == n2.state());
  CHECK(i1.proj.prev_lower.data<float>() == b.y_prev_lower_proj.data<float>());  // the batch's own: rollouts write it
  CHECK(i1.proj.gt_upper.shape() == nn::Shape({cfg.train.batch, data::kWindow, model::kUpperDim}));
  CHECK(i1.traj.gt_lower.get(5) == b.y_traj.get(model::kUpperDim + 5));
  CHECK(i1.proj.noise.prev_keep.shape() == nn::Shape({cfg.train.batch, data::kWindow, model::kLowerDim}));
  TrainConfig per_sample = cfg;
  per_sample.cvae.prev_dropout_mode = "sample";
  CHECK(training_inputs(b, per_sample, n1).proj.noise.prev_keep.shape() == nn::Shape({cfg.train.batch, 1, 1}));
  const model::LossTargets tg = training_targets(b, i1, off);
  CHECK(tg.upper_proj.data<float>() == i1.proj.gt_upper.data<float>());
  CHECK(tg.offsets.data<float>() == off.data<float>());

  // The same batch, 40 updates: Eq. 1 falls; the rate is the schedule's.
  std::vector<double> total;
  for (int64_t s = 0; s < 40; ++s) {
    const StepResult r = step.run(b, off, s);
    CHECK(r.lr == cfg.lr_schedule().at(s));
    CHECK(step.adam().lr() == r.lr);
    CHECK(r.grad_norm > 0);
    REQUIRE(r.terms.size() == 16);
    total.push_back(r.total);
  }
  CHECK(net.is_training());
  CHECK(step.adam().step_count() == 40);
  const double first = (total[0] + total[1] + total[2]) / 3, last = (total[37] + total[38] + total[39]) / 3;
  INFO("loss " << first << " -> " << last);
  CHECK(last < 0.8 * first);
}

TEST_CASE("parts: the logger writes a row per step and a line per window, and truncates on resume",
          "[trainer][parts]") {
  TrainConfig cfg = ci_config(tmp_dir("parts_log"));
  cfg.train.log_every = 2;
  cfg.train.steps = 6;
  fs::create_directories(cfg.train.out_dir);
  auto result = [](int64_t s) {
    StepResult r;
    r.lr = 1e-3;
    r.total = 10.0 - double(s);
    r.grad_norm = 0.5;
    r.terms = {{"a", double(s)}, {"b", 2.0 * double(s)}};
    return r;
  };
  Metrics m;
  m.mjpe = 3.0;
  std::vector<std::string> said;
  const std::string train_csv = cfg.train.out_dir + "/train_log.csv", val_csv = cfg.train.out_dir + "/val_log.csv";
  {
    TrainLog log(cfg, 0, 0, [&](const std::string& l) { said.push_back(l); }, false);
    for (int64_t s = 1; s <= 5; ++s) {
      log.step(s, result(s));
      if (s % 2 == 1) log.validation(s, m, m);
    }
    CHECK(log.term_names() == std::vector<std::string>{"a", "b"});
    // Means over each log window (steps 1-2, then 3-4), "total" last.
    CHECK(log.first_terms() == std::vector<double>{1.5, 3.0, 8.5});
    CHECK(log.last_terms() == std::vector<double>{3.5, 7.0, 6.5});
    CHECK(log.seconds() >= 0);
  }
  REQUIRE(said.size() == 3 + 2);  // validations at steps 1, 3, 5; window lines at steps 2, 4
  CHECK(said[1].rfind("step 2/6 | loss 8.0000 | ", 0) == 0);
  CHECK(said[1].find("\n  terms (mean of 2 steps): a=1.5 b=3") != std::string::npos);
  CHECK(said[2].rfind("val  step 3: MPPE 0.00 MPRE 0.00 MJPE 3.00", 0) == 0);
  CHECK(said[2].find("mean-pose baseline MJPE 3.00 cm (1.0x ours)") != std::string::npos);
  std::vector<std::string> rows = lines_of(train_csv);
  REQUIRE(rows.size() == 6);
  CHECK(rows[0] == "step,lr,total,a,b,grad_norm,seconds");
  CHECK(rows[3].rfind("3,0.001,7,3,6,0.5,", 0) == 0);
  REQUIRE(lines_of(val_csv).size() == 4);
  CHECK(lines_of(val_csv)[0].rfind("step,blend_MPPE,", 0) == 0);
  CHECK(lines_of(val_csv)[2].rfind("3,", 0) == 0);

  // Resumed at step 3: the rows of steps 1-3 and the validations up to step 3 stay, the
  // header is not written again, and step 4 follows step 3.
  {
    TrainLog log(cfg, 3, 12.5, quiet, false);
    log.step(4, result(4));
    CHECK(log.seconds() >= 12.5);  // the earlier part's seconds continue
  }
  rows = lines_of(train_csv);
  REQUIRE(rows.size() == 5);
  CHECK(rows[0] == "step,lr,total,a,b,grad_norm,seconds");
  CHECK(rows[3].rfind("3,", 0) == 0);
  CHECK(rows[4].rfind("4,0.001,6,4,8,0.5,", 0) == 0);
  const std::vector<std::string> vrows = lines_of(val_csv);
  REQUIRE(vrows.size() == 3);
  CHECK(vrows[2].rfind("3,", 0) == 0);
  // A fresh run starts new files.
  { TrainLog log(cfg, 0, 0, quiet, false); }
  CHECK(lines_of(train_csv).empty());
  CHECK(lines_of(val_csv).size() == 1);
}

TEST_CASE("parts: the checkpoint policy writes last when due, best only when validation improves, and resumes",
          "[trainer][parts]") {
  TrainConfig cfg = ci_config(tmp_dir("parts_ckpt"));
  cfg.train.checkpoint_every = 3;
  cfg.train.steps = 10;
  fs::create_directories(cfg.train.out_dir);
  nn::Rng init(cfg.train.seed);
  model::FModel net(cfg.model.net, init);
  nn::Adam adam(net.named_parameters(), {});
  nn::Rng noise(5);
  RunStart start;
  start.mean_pose.assign(size_t(data::kFullDim), 0.25f);
  CheckpointPolicy policy(cfg, net, adam, noise, start, 60.0);
  const std::string last = policy.last_path(), best = policy.best_path();
  CHECK(last == cfg.train.out_dir + "/last.h5");
  for (int64_t s = 1; s <= 10; ++s) {
    const bool wrote = policy.after_step(s, double(s));
    CHECK(wrote == (s % 3 == 0 || s == 10));
    if (wrote) CHECK(step_of(last) == s);
  }
  CHECK(!fs::exists(best));
  CHECK(policy.after_validation(2, 5.0, 2.0));  // the first validation is the best so far
  CHECK(step_of(best) == 2);
  CHECK(!policy.after_validation(4, 6.0, 4.0));  // worse: best.h5 stays step 2's
  CHECK(!policy.after_validation(5, std::nan(""), 5.0));
  CHECK(step_of(best) == 2);
  CHECK(policy.after_validation(6, 4.0, 6.0));
  CHECK(step_of(best) == 6);
  CHECK(policy.best_mjpe() == 4.0);

  // Resuming from last: weights, Adam, the noise stream, the step, the mean pose, the best
  // MJPE and the seconds come back.
  (void)noise.uniform();
  const auto rng_at_save = noise.state();
  net.named_parameters()[0].second.data<float>()[0] += 1.f;  // differs from a fresh model
  policy.write_last(7, 7.5);
  nn::Rng init2(cfg.train.seed);
  model::FModel net2(cfg.model.net, init2);
  nn::Adam adam2(net2.named_parameters(), {});
  nn::Rng noise2(99);
  const RunStart r = resume_run(last, cfg, net2, adam2, noise2);
  CHECK(r.step == 7);
  CHECK(r.best_mjpe == 4.0);
  CHECK(r.seconds == 7.5);
  CHECK(r.mean_pose == start.mean_pose);
  CHECK(noise2.state() == rng_at_save);
  CHECK(same_state(net, net2));
  CHECK(model::load_fmodel(last).fps == 60.0);
  // A run with another seed (another trajectory) may not resume it.
  TrainConfig other = cfg;
  other.train.seed = 2;
  const std::string m = error_of([&] { resume_run(last, other, net2, adam2, noise2); });
  CHECK(m.find(last + ": checkpoint was written by a run with a different model, seed") != std::string::npos);
  // Temporaries of a dead process's save are removed, and said.
  const pid_t dead = fork();
  if (dead == 0) _exit(0);
  waitpid(dead, nullptr, 0);
  const std::string torn = last + ".tmp." + std::to_string(dead);
  std::ofstream(torn) << "torn";
  std::vector<std::string> said;
  remove_stale_saves({last}, [&](const std::string& l) { said.push_back(l); });
  CHECK(!fs::exists(torn));
  REQUIRE(said.size() == 1);
  CHECK(said[0].find("(a temporary file left by an interrupted save)") != std::string::npos);
}

TEST_CASE("parts: the validation hook is evaluate_online on the first validation clips", "[trainer][parts]") {
  TrainConfig cfg = ci_config(tmp_dir("parts_val"));
  cfg.eval.val_max_frames = 40;
  cfg.train.val_every = 30;
  DataSource data(cfg, quiet);
  nn::Rng init(cfg.train.seed);
  model::FModel net(cfg.model.net, init);
  const std::vector<float> pose = data.normalise(net);
  const ValidationHook hook(cfg, data.val_clips(), pose);
  REQUIRE(hook.active());
  CHECK(!hook.due(29));
  CHECK(hook.due(30));
  CHECK(hook.due(cfg.train.steps));
  net.train();
  const Validation v = hook.run(net);
  CHECK(net.is_training());
  CHECK(v.seconds >= 0);
  OnlineOptions oo;
  oo.max_frames = 40;
  oo.seed = cfg.train.seed + 11;
  oo.mean_pose = pose;
  oo.features = cfg.model.features;
  std::vector<const data::Clip*> clips;
  for (const data::Clip& c : data.val_clips()) clips.push_back(&c);
  const OnlineResult r = evaluate_online(net, clips, oo);
  CHECK(v.val.mjpe == r.blend.result().mjpe);
  CHECK(v.val.frames == r.blend.result().frames);
  CHECK(v.baseline.mjpe == r.baseline.result().mjpe);
  CHECK(v.val.frames > 0);
  // Without validation clips nothing is due.
  const std::vector<data::Clip> none;
  CHECK(!ValidationHook(cfg, none, {}).due(30));
}

TEST_CASE("parts: the learning rate enters a schedule once, calibration's is nn::LrSchedule's cosine",
          "[trainer][parts]") {
  TrainConfig cfg;  // built in code, not read from TOML
  cfg.optim.lr = 0.25;
  cfg.train.steps = 77;
  cfg.optim.schedule.kind = nn::LrSchedule::Kind::Cosine;
  cfg.optim.schedule.warmup_steps = 7;
  const nn::LrSchedule s = cfg.lr_schedule();
  CHECK(s.base_lr == 0.25);
  CHECK(s.total_steps == 77);
  CHECK(s.warmup_steps == 7);
  CHECK(s.at(6) == 0.25);
  CHECK(s.at(77) == 0.0);
  // Calibration: cosine from calib.lr to 0 over calib.steps, the rate its inline formula
  // gave before it used the schedule (to rounding: pi t there was pi step / steps).
  cfg.calib.lr = 3e-3;
  cfg.calib.steps = 200;
  const nn::LrSchedule c = cfg.calib.lr_schedule();
  CHECK(c.kind == nn::LrSchedule::Kind::Cosine);
  for (int64_t step = 0; step < cfg.calib.steps; ++step) {
    INFO("step " << step);
    CHECK(c.at(step) ==
          Approx(cfg.calib.lr * 0.5 * (1 + std::cos(M_PI * double(step) / double(cfg.calib.steps)))).epsilon(1e-12));
  }
}

TEST_CASE("parts: train_fmodel is its parts composed, bit for bit", "[trainer][parts]") {
  const std::string dir = tmp_dir("parts_compose");
  TrainConfig cfg = ci_config(dir);
  cfg.train.steps = 12;
  cfg.train.val_every = 5;
  cfg.train.checkpoint_every = 4;
  cfg.eval.val_max_frames = 40;
  cfg.cvae.prev_rollout = 0.5;  // the step's rollouts draw from the noise stream too
  TrainerOptions o;
  o.log = quiet;
  o.progress = false;
  const TrainSummary sum = train_fmodel(cfg, o);
  REQUIRE(sum.losses.size() == 12);

  // The same run, step by step, with the parts.
  TrainConfig by_hand = cfg;
  by_hand.train.out_dir = dir + "/by_hand";
  fs::create_directories(by_hand.train.out_dir);
  DataSource data(by_hand, quiet);
  nn::Rng init(cfg.train.seed);
  model::FModel net(cfg.model.net, init);
  nn::Rng noise(cfg.train.seed + 101);
  TrainStep step(net, data.windows(), by_hand, noise, last_checkpoint_path(by_hand));
  RunStart start;
  start.mean_pose = data.normalise(net);
  CheckpointPolicy checkpoints(by_hand, net, step.adam(), noise, start, data.windows().fps());
  const ValidationHook validation(by_hand, data.val_clips(), start.mean_pose);
  std::vector<Metrics> vals;
  data::Batch b;
  net.train();
  for (int64_t s = 0; s < by_hand.train.steps; ++s) {
    nn::Tensor off;
    data.next(b, off);
    const StepResult r = step.run(b, off, s);
    INFO("step " << s);
    CHECK(r.total == sum.losses[size_t(s)]);
    if (validation.due(s + 1)) {
      vals.push_back(validation.run(net).val);
      checkpoints.after_validation(s + 1, vals.back().mjpe, 0);
    }
    checkpoints.after_step(s + 1, 0);
  }
  REQUIRE(vals.size() == 3);  // steps 5, 10, 12
  CHECK(vals.back().mjpe == sum.val.mjpe);
  const model::LoadedFModel composed = model::load_fmodel(cfg.train.out_dir + "/last.h5");
  const model::LoadedFModel parts = model::load_fmodel(checkpoints.last_path());
  CHECK(composed.step == 12);
  CHECK(same_state(*composed.model, *parts.model));
  CHECK(same_state(*composed.model, net));
  CHECK(model::load_fmodel(cfg.train.out_dir + "/best.h5").step == model::load_fmodel(checkpoints.best_path()).step);
}
