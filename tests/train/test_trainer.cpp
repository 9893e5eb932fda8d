// Training end to end on generated data: every loss term falls, resume is bitwise exact,
// interruption leaves a loadable checkpoint, bad data and divergence give clear errors.
#include <catch2/catch.hpp>

#include <csignal>
#include <filesystem>
#include <map>
#include <fstream>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>

#include "data/synth.h"
#include "model/model_file.h"
#include "model/networks.h"
#include "model/reconstruct.h"
#include "nn/checkpoint.h"
#include "nn/tape.h"
#include "support/helpers.h"
#include "train_helpers.h"
#include "train/evaluate.h"
#include "train/trainer.h"

using diva::test::ci_config;
using diva::test::error_of;
using diva::test::quiet;
using diva::test::tmp_dir;

using namespace diva;
using namespace diva::train;
namespace fs = std::filesystem;

TEST_CASE("trainer: a ci.toml run on generated data lowers every loss term", "[trainer]") {
  const std::string dir = tmp_dir("falls");
  TrainConfig cfg = ci_config(dir);
  TrainSummary s = train_fmodel(cfg, quiet());
  REQUIRE(s.end_step == cfg.train.steps);
  REQUIRE(s.term_names.size() == 16);
  for (size_t i = 0; i < s.term_names.size(); ++i) {
    INFO(s.term_names[i] << ": " << s.first_terms[i] << " -> " << s.last_terms[i]);
    CHECK(s.last_terms[i] < s.first_terms[i]);
  }
  CHECK(s.has_val);
  CHECK(std::isfinite(s.val.mjpe));
  CHECK(fs::exists(cfg.train.out_dir + "/last.h5"));
  CHECK(fs::exists(cfg.train.out_dir + "/best.h5"));
  {  // the checkpoint records the rate of its training data
    const model::LoadedFModel lm = model::load_fmodel(cfg.train.out_dir + "/last.h5");
    CHECK(lm.fps_recorded);
    CHECK(lm.fps == 60.0);
  }
  // The CSV log has a header and one row per step.
  std::ifstream csv(cfg.train.out_dir + "/train_log.csv");
  std::string line;
  int rows = -1;
  while (std::getline(csv, line)) ++rows;
  CHECK(rows == cfg.train.steps);
}

TEST_CASE("trainer: a resumed run equals an uninterrupted one bitwise", "[trainer]") {
  const std::string dir = tmp_dir("resume");
  TrainConfig cfg = ci_config(dir);
  cfg.train.steps = 24;
  // With scheduled sampling, whose rollouts draw from the saved noise stream and run the
  // model in eval mode between training steps.
  cfg.cvae.prev_rollout = 0.5;
  cfg.cvae.prev_rollout_ramp = 12;
  cfg.train.val_every = 1000;
  cfg.optim.schedule.kind = nn::LrSchedule::Kind::Cosine;
  cfg.optim.schedule.warmup_steps = 5;
  const TrainSummary full = train_fmodel(cfg, quiet());
  REQUIRE(full.losses.size() == 24);

  TrainConfig part = cfg;
  part.train.out_dir = dir + "/run2";
  TrainerOptions o = quiet();
  o.stop_after = 10;
  const TrainSummary first = train_fmodel(part, o);
  CHECK(first.interrupted);
  REQUIRE(first.losses.size() == 10);
  // Issue 18: a run killed while saving left last.h5.tmp.<pid> behind for good. The next
  // start of the run removes the temporaries of processes that are gone, and says so;
  // those of a live process (pid 1 here) are left alone.
  const pid_t dead = fork();
  if (dead == 0) _exit(0);
  waitpid(dead, nullptr, 0);
  const std::string stale = part.train.out_dir + "/last.h5.tmp." + std::to_string(dead);
  const std::string stale_best = part.train.out_dir + "/best.h5.tmp." + std::to_string(dead);
  const std::string live = part.train.out_dir + "/last.h5.tmp.1";
  for (const std::string& p : {stale, stale_best, live}) std::ofstream(p) << "torn";
  TrainerOptions r = quiet();
  std::vector<std::string> lines;
  r.log = [&](const std::string& l) { lines.push_back(l); };
  r.resume = part.train.out_dir + "/last.h5";
  const TrainSummary second = train_fmodel(part, r);
  CHECK(!fs::exists(stale));
  CHECK(!fs::exists(stale_best));
  CHECK(fs::exists(live));
  fs::remove(live);
  // At the start: before the run looks at its data.
  auto line_of = [&](const std::string& text) {
    for (size_t i = 0; i < lines.size(); ++i)
      if (lines[i].find(text) != std::string::npos) return int(i);
    return -1;
  };
  CHECK(line_of("removed " + stale + " (a temporary file left by an interrupted save)") >= 0);
  CHECK(line_of("removed " + stale) < line_of("data: "));
  REQUIRE(second.start_step == 10);
  REQUIRE(second.losses.size() == 14);
  for (size_t i = 0; i < 10; ++i) CHECK(first.losses[i] == full.losses[i]);
  for (size_t i = 0; i < 14; ++i) {
    INFO("step " << 10 + i);
    CHECK(second.losses[i] == full.losses[10 + i]);
  }
  // The resumed run's train_log.csv is the uninterrupted one's, every row (the resume
  // step's included), but for the wall-clock seconds.
  auto rows = [](const std::string& path) {
    std::ifstream in(path);
    std::vector<std::string> v;
    for (std::string l; std::getline(in, l);) v.push_back(l.substr(0, l.rfind(',')));
    return v;
  };
  const std::vector<std::string> want = rows(cfg.train.out_dir + "/train_log.csv");
  CHECK(want.size() == 25);
  CHECK(rows(part.train.out_dir + "/train_log.csv") == want);
}

TEST_CASE("trainer: a rolled-out previous lower body is what the online protocol feeds back", "[trainer][rollout]") {
  // Windows at the first starts of a clip, rolled out over at least as many windows as lie
  // before them: the chain starts at the clip's first window with no history, as
  // evaluate_online's does, so the next prediction must be the one evaluate_online makes.
  nn::Rng rng(4);
  data::GenClipOptions go;
  go.seconds = 3;
  std::vector<data::Clip> clips = {data::generate_clip(data::sample_subject("s03", rng),
                                                       {data::Category::Walk, data::Category::Kick}, 5, go, "roll")};
  const data::Clip& clip = clips[0];
  data::WindowDataset ds(clips);
  TrainConfig cfg = ci_config(tmp_dir("rollout"));
  cfg.cvae.prev_rollout = 1;
  cfg.cvae.prev_rollout_windows = 3;
  nn::Rng init(2);
  model::FModel net(cfg.model.net, init);
  const data::NormStats ns = ds.compute_stats(500, 1);
  auto t81 = [](const std::vector<float>& v) { return nn::Tensor::from_vector(v, {81}); };
  net.set_normalization(t81(ns.mean_proj), t81(ns.std_proj), t81(ns.mean_traj), t81(ns.std_traj));
  // An untrained L-Model barely reads its previous lower body; amplify that part of its
  // condition's embedding so that a wrong history shows in the pose.
  for (model::PModel* p : {net.proj.get(), net.traj.get()}) {
    float* w = p->l->dec_cond->weight.data<float>();
    for (int64_t o = 0; o < cfg.model.net.dim; ++o)
      for (int64_t c = model::kUpperDim; c < model::kUpperDim + model::kLowerDim; ++c) w[o * model::kCondDim + c] *= 30.f;
  }
  std::vector<int64_t> idx = {0, 1, 2, 3, 40};
  data::Batch b;
  ds.fill(idx.data(), int64_t(idx.size()), b);
  const nn::Tensor gt_prev = b.y_prev_lower_proj.clone();
  nn::Rng noise(1);
  rollout_prev_lower(net, ds, b, {0, 1, 2, 3, 4}, cfg, noise);

  std::map<int64_t, model::Pose> online;  // frame -> world pose
  OnlineOptions oo;
  oo.max_frames = 4;
  oo.on_frame = [&](int, int64_t frame, const model::Pose& w, const float*) { online[frame] = w; };
  evaluate_online(net, {&clip}, oo);
  nn::NoGrad ng;
  net.eval();
  model::FModelInputs in;
  in.proj.x = b.x_proj;
  in.traj.x = b.x_traj;
  in.proj.prev_lower = b.y_prev_lower_proj;
  in.traj.prev_lower = b.y_prev_lower_traj;
  in.proj.zero_z = in.traj.zero_z = true;
  in.traj_to_proj = b.traj_to_proj;
  const model::FModelOut out = net.forward(in, nullptr);
  const int64_t T = data::kWindow;
  for (int64_t i = 0; i < 4; ++i) {
    INFO("window " << i);
    const float* x = b.x_proj.data<float>() + (i * T + T - 1) * data::kFeatureDim;
    const model::Pose p = model::reconstruct_pose(out.full.data<float>() + (i * T + T - 1) * data::kFullDim,
                                                  model::Vec3(x[0], x[1], x[2]), clip.offsets);
    const model::Mat3 R = b.frames[size_t(i)].proj.rotation();
    const model::Pose& want = online.at(i + T);
    double err = 0;
    for (int j = 0; j < model::kNumSegments; ++j)
      err = std::max(err, (R * p.pos[size_t(j)] + b.frames[size_t(i)].proj.origin - want.pos[size_t(j)]).norm());
    CHECK(err < 3e-6);
  }
  // The first window has no history; a later one's is the model's, not the ground truth.
  for (int64_t k = 0; k < T * data::kLowerDim; ++k) REQUIRE(b.y_prev_lower_proj.get(k) == 0.0);
  double diff = 0;
  for (int64_t k = 4 * T * data::kLowerDim; k < 5 * T * data::kLowerDim; ++k)
    diff = std::max(diff, std::abs(b.y_prev_lower_proj.get(k) - gt_prev.get(k)));
  CHECK(diff > 0.05);
}

TEST_CASE("trainer: AvatarPoser, the regression baseline and a single stream train on generated data",
          "[trainer][baseline]") {
  const std::string dir = tmp_dir("variants");
  for (const auto& [arch, streams] : {std::pair{model::Arch::AvatarPoser, model::Streams::Both},
                                      std::pair{model::Arch::Regress, model::Streams::Both},
                                      std::pair{model::Arch::DivaTrack, model::Streams::Traj}}) {
    INFO(model::arch_name(arch) << ", streams " << model::streams_name(streams));
    TrainConfig cfg = ci_config(dir);
    cfg.model.net.arch = arch;
    cfg.model.net.streams = streams;
    cfg.train.steps = 60;
    cfg.train.val_every = 60;
    cfg.eval.val_clips = 1;
    cfg.eval.val_max_frames = 30;
    const TrainSummary s = train_fmodel(cfg, quiet());
    REQUIRE(s.end_step == 60);
    for (size_t i = 0; i < s.term_names.size(); ++i) {
      INFO(s.term_names[i] << ": " << s.first_terms[i] << " -> " << s.last_terms[i]);
      if (s.term_names[i] != "consist") CHECK(s.last_terms[i] < s.first_terms[i]);
    }
    CHECK(s.has_val);
    CHECK(std::isfinite(s.val.mjpe));
  }
}

TEST_CASE("trainer: SIGINT and SIGKILL leave a loadable checkpoint", "[trainer]") {
  const std::string dir = tmp_dir("kill");
  TrainConfig cfg = ci_config(dir);
  (void)train_fmodel([&] {  // make the dataset first, so the child starts training at once
    TrainConfig c = cfg;
    c.train.steps = 1;
    return c;
  }(), quiet());
  const std::string bin = std::string(DIVA_BINARY_DIR) + "/divatrain";
  REQUIRE(fs::exists(bin));
  for (int sig : {SIGINT, SIGKILL}) {
    const std::string out = dir + (sig == SIGINT ? "/int" : "/kill");
    const pid_t pid = fork();
    if (pid == 0) {
      std::freopen("/dev/null", "w", stdout);  // keep the test log readable
      const std::string cfgp = std::string(DIVA_SOURCE_DIR) + "/configs/ci.toml";
      const std::string a1 = "train.steps=100000", a2 = "train.checkpoint_every=3", a3 = "data.gen_dir=\"" + dir + "/data\"";
      execl(bin.c_str(), bin.c_str(), "train", "--config", cfgp.c_str(), "--out", out.c_str(), "--set", a1.c_str(),
            "--set", a2.c_str(), "--set", a3.c_str(), "--threads", "1", static_cast<char*>(nullptr));
      _exit(127);
    }
    REQUIRE(pid > 0);
    for (int i = 0; i < 600 && !fs::exists(out + "/last.h5"); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    std::this_thread::sleep_for(std::chrono::milliseconds(700));
    kill(pid, sig);
    int status = 0;
    waitpid(pid, &status, 0);
    if (sig == SIGINT) {
      CHECK(WIFEXITED(status));
      CHECK(WEXITSTATUS(status) == 130);  // stopped cleanly after writing a checkpoint
    } else {
      CHECK(WIFSIGNALED(status));
    }
    REQUIRE(fs::exists(out + "/last.h5"));
    nn::Rng rng(1);
    model::FModel net(cfg.model.net, rng);
    nn::CheckpointInfo info = nn::load_checkpoint(out + "/last.h5", net);
    CHECK(info.step > 0);
    CHECK(info.has_rng);
  }
}

TEST_CASE("trainer: a generated dataset is made by one process at a time (its lock)", "[trainer]") {
  const std::string dir = tmp_dir("gen_lock");
  const std::string data = dir + "/data";
  fs::create_directories(data);
  // Hold the generation lock, as a run that is generating would; a second process asked for
  // the same dataset waits for it, then finds no manifest and generates the data itself.
  const int fd = ::open((data + "/.generate.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);  // not the child's
  REQUIRE(fd >= 0);
  REQUIRE(::flock(fd, LOCK_EX) == 0);
  const std::string bin = std::string(DIVA_BINARY_DIR) + "/divatrain";
  REQUIRE(fs::exists(bin));
  const pid_t pid = fork();
  if (pid == 0) {
    std::freopen("/dev/null", "w", stdout);
    const std::string cfgp = std::string(DIVA_SOURCE_DIR) + "/configs/ci.toml";
    const std::string gen = "data.gen_dir=\"" + data + "\"";
    execl(bin.c_str(), bin.c_str(), "data", "--config", cfgp.c_str(), "--set", gen.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  REQUIRE(pid > 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // generating takes about 0.1 s
  int status = 0;
  CHECK(waitpid(pid, &status, WNOHANG) == 0);  // still waiting for the lock
  CHECK(!fs::exists(data + "/manifest.tsv"));
  ::close(fd);  // releases the lock
  REQUIRE(waitpid(pid, &status, 0) == pid);
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  CHECK(fs::exists(data + "/manifest.tsv"));
  // A run asked for it now uses it, and says so.
  TrainConfig cfg = ci_config(dir);
  std::vector<std::string> said;
  CHECK(ensure_dataset(cfg.data, [&](const std::string& l) { said.push_back(l); }) == data);
  REQUIRE(said.size() == 1);
  CHECK(said[0] == "data: using generated dataset " + data);
}

TEST_CASE("trainer: bad data and divergence stop with clear messages", "[trainer]") {
  const std::string dir = tmp_dir("bad");
  TrainConfig cfg = ci_config(dir);
  cfg.data.dir = dir + "/nowhere";
  CHECK(error_of([&] { train_fmodel(cfg, quiet()); }).find("no manifest.tsv") != std::string::npos);

  // A corrupted clip file names the file.
  TrainConfig good = ci_config(dir);
  good.train.steps = 1;
  (void)train_fmodel(good, quiet());
  std::string victim;
  for (const auto& e : fs::directory_iterator(dir + "/data"))
    if (e.path().extension() == ".h5") victim = e.path().string();
  REQUIRE(!victim.empty());
  fs::resize_file(victim, fs::file_size(victim) / 3);
  const std::string m = error_of([&] { train_fmodel(good, quiet()); });
  INFO(m);
  CHECK(m.find(fs::path(victim).filename().string()) != std::string::npos);

  // An absurd learning rate diverges: the run names the term or gradient and keeps the
  // last good checkpoint.
  const std::string dir2 = tmp_dir("nan");
  TrainConfig nan = ci_config(dir2);
  nan.optim.lr = 1e30;
  nan.optim.clip_grad = 0;
  nan.train.checkpoint_every = 1;
  const std::string msg = error_of([&] { train_fmodel(nan, quiet()); });
  INFO(msg);
  CHECK((msg.find("loss term") != std::string::npos || msg.find("gradient is not finite") != std::string::npos));
  CHECK(msg.find("last good checkpoint") != std::string::npos);
}

TEST_CASE("trainer: calibration MLP learns bone offsets and reports Table 3 errors", "[trainer][calib]") {
  const std::string dir = tmp_dir("calib");
  TrainConfig cfg = ci_config(dir);
  cfg.calib.steps = 300;
  CalibSummary s = train_calibration(cfg, quiet());
  REQUIRE(s.losses.size() == 300);
  const double first = (s.losses[0] + s.losses[1] + s.losses[2]) / 3;
  const double last = (s.losses[297] + s.losses[298] + s.losses[299]) / 3;
  INFO("calibration loss " << first << " -> " << last << " m; mean bone error " << s.mean_error_cm << " cm");
  CHECK(last < 0.5 * first);
  REQUIRE(s.joint_names.size() == 14);
  CHECK(s.joint_names.front() == "Chest");
  CHECK(s.joint_names.back() == "Toe");
  for (double e : s.bone_error_cm) CHECK(std::isfinite(e));
  CHECK(s.mean_error_cm < 10.0);  // bones are 5-50 cm; an untrained MLP is off by about that much
  CHECK(fs::exists(s.checkpoint));
}

TEST_CASE("trainer: a generated dataset made with other options is refused, naming them", "[trainer]") {
  const std::string dir = tmp_dir("stamp");
  DataConfig d = ci_config(dir).data;
  std::vector<std::string> lines;
  auto log = [&](const std::string& s) { lines.push_back(s); };
  REQUIRE(ensure_dataset(d, log) == d.gen_dir);  // generates
  REQUIRE(fs::exists(d.gen_dir + "/generator.txt"));
  lines.clear();
  CHECK(ensure_dataset(d, log) == d.gen_dir);  // the same options: reused
  REQUIRE(!lines.empty());
  CHECK(lines.back().find("using generated dataset") != std::string::npos);

  DataConfig other = d;
  other.gen_subjects = d.gen_subjects + 1;
  other.gen_hours = d.gen_hours * 2;
  const std::string m = error_of([&] { ensure_dataset(other, log); });
  INFO(m);
  CHECK(m.find(d.gen_dir) != std::string::npos);
  CHECK(m.find("subjects: the folder has " + std::to_string(d.gen_subjects) + ", asked for " +
               std::to_string(other.gen_subjects)) != std::string::npos);
  CHECK(m.find("hours: the folder has") != std::string::npos);
  CHECK(m.find("seed:") == std::string::npos);  // only what differs
  CHECK(m.find("Delete the folder") != std::string::npos);

  // A dataset from before the stamp existed is used as it is, and the log says so.
  fs::remove(d.gen_dir + "/generator.txt");
  lines.clear();
  CHECK(ensure_dataset(other, log) == d.gen_dir);
  CHECK(lines.back().find("not checked") != std::string::npos);
}
