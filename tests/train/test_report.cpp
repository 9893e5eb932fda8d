// Evaluation reports: the three streams, the calibrated skeleton, per-category and
// per-segment breakdowns, JSON/CSV output; checkpoints rebuild their own models.
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "data/resample.h"
#include "data/synth.h"
#include "model/model_file.h"
#include "nn/checkpoint.h"
#include "train/config.h"
#include "train/evaluate.h"
#include "train/report.h"

using namespace diva;
using namespace diva::train;
namespace fs = std::filesystem;

namespace {
TrainConfig tiny_config() {
  TrainConfig c = TrainConfig::from_toml(nn::Toml::load(std::string(DIVA_SOURCE_DIR) + "/configs/ci.toml"));
  return c;
}
std::string slurp(const std::string& p) {
  std::ifstream f(p);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}
}  // namespace

TEST_CASE("report: evaluation of a checkpointed model, with calibrated skeletons", "[report]") {
  const fs::path dir = fs::temp_directory_path() / "diva_report_test";
  fs::create_directories(dir);
  const TrainConfig cfg = tiny_config();
  // A checkpoint written the way the trainer writes one rebuilds the same model.
  nn::Rng rng(4);
  model::FModel net(cfg.model.net, rng);
  nn::CheckpointInfo info;
  info.config = cfg.to_toml();
  info.step = 7;
  const std::string ck = (dir / "f.h5").string();
  nn::save_checkpoint(ck, net, nullptr, info);
  model::LoadedFModel lm = model::load_fmodel(ck);
  CHECK(lm.step == 7);
  CHECK(!lm.fps_recorded);  // written before the training rate was stored: taken as 60 Hz
  CHECK(lm.fps == 60.0);
  CHECK(lm.model->num_parameters() == net.num_parameters());
  CHECK(lm.model->blend->embed_x->weight.to_vector() == net.blend->embed_x->weight.to_vector());
  // The training rate, when recorded, is read back; outside a clip's range it is refused
  // by name (a checkpoint may come from anyone).
  for (const double fps : {90.0, 0.0, 1e6}) {
    const std::string p = (dir / "rate.h5").string();
    nn::save_checkpoint(p, net, nullptr, info, [&](h5::File& f) {
      f.create_group("train");
      f.set_attr("train", "fps", fps);
    });
    INFO(fps);
    if (fps == 90.0) {
      const model::LoadedFModel r = model::load_fmodel(p);
      CHECK(r.fps_recorded);
      CHECK(r.fps == 90.0);
    } else {
      CHECK_THROWS_WITH(model::load_fmodel(p), Catch::Contains("attribute /train fps = ") &&
                                            Catch::Contains("expected the training data's frame rate in (0, 10000]"));
    }
  }
  model::CalibModel cm(cfg.model.calib_hidden, rng);
  nn::save_checkpoint((dir / "c.h5").string(), cm, nullptr, info);
  // Without its body convention (written before it was recorded): convention 1, refused.
  CHECK_THROWS_WITH(model::load_calib((dir / "c.h5").string()), Catch::Contains("trained in body convention 1"));
  nn::save_checkpoint((dir / "c.h5").string(), cm, nullptr, info, [](h5::File& f) { model::write_calib_meta(f); });
  CHECK_THROWS_AS(model::load_fmodel((dir / "c.h5").string()), Error);  // a calibration model is not an F-Model
  model::LoadedCalib lc = model::load_calib((dir / "c.h5").string());

  nn::Rng srng(2);
  data::GenClipOptions go;
  go.seconds = 3;
  std::vector<data::Clip> clips;
  clips.push_back(data::generate_clip(data::sample_subject("a", srng), {data::Category::Walk}, 1, go, "a"));
  clips.push_back(data::generate_clip(data::sample_subject("b", srng), {data::Category::Squat, data::Category::Idle}, 2, go, "b"));
  std::vector<const data::Clip*> ptrs{&clips[0], &clips[1]};
  EvalRequest req;
  req.calib = lc.model.get();
  req.mean_pose = mean_last_frame_pose(clips, 100, 1);
  req.max_frames = 40;
  int calls = 0;
  req.progress = [&](const std::string&, int, int) { ++calls; };
  EvalReport r = evaluate_clips(*lm.model, ptrs, req);
  CHECK(r.frames == 80);
  CHECK(r.blend.frames == 80);
  CHECK(r.proj.frames == 80);
  CHECK(r.baseline.frames == 80);
  CHECK(r.has_calibrated);
  CHECK(r.calibrated.frames == 80);
  CHECK(r.calib_bone_error_cm > 0);
  CHECK(calls == 4);
  CHECK(r.by_segment.size() == 23);
  CHECK(r.by_segment[model::Head].first < 1e-3);  // the head position is the tracker's
  CHECK(!r.by_category.empty());
  const std::string text = format_report(r);
  CHECK(text.find("Table 2 layout") != std::string::npos);
  CHECK(text.find("DivaTrack* (calibrated)") != std::string::npos);
  CHECK(text.find("R_traj") != std::string::npos);
  write_report_json((dir / "r.json").string(), r);
  write_report_csv((dir / "r.csv").string(), r);
  const std::string js = slurp((dir / "r.json").string());
  CHECK(js.find("\"blend\": {\"frames\": 80") != std::string::npos);
  CHECK(js.find("\"LeftToe\"") != std::string::npos);
  const std::string cs = slurp((dir / "r.csv").string());
  CHECK(cs.rfind("set,name,frames,MPPE", 0) == 0);
  CHECK(cs.find("overall,calibrated,80") != std::string::npos);
}

// Issue 13: what divaeval must refuse, each before any evaluation runs (the progress
// callback never fires), with a message that says what is wrong.
TEST_CASE("report: short clips, another frame rate and missing calibration poses are clear errors up front", "[report]") {
  const fs::path dir = fs::temp_directory_path() / "diva_report_refusals";
  fs::create_directories(dir);
  const TrainConfig cfg = tiny_config();
  nn::Rng rng(4);
  model::FModel net(cfg.model.net, rng);
  model::CalibModel cm(cfg.model.calib_hidden, rng);
  nn::Rng srng(2);
  data::GenClipOptions go;
  go.seconds = 3;
  const data::Clip good = data::generate_clip(data::sample_subject("a", srng), {data::Category::Walk}, 1, go, "good");
  go.seconds = 0.4;  // 24 frames: shorter than one window of 30
  const data::Clip tiny = data::generate_clip(data::sample_subject("b", srng), {data::Category::Walk}, 2, go, "tiny");
  int calls = 0;
  EvalRequest req;
  req.progress = [&](const std::string&, int, int) { ++calls; };
  // Every clip shorter than a window: nothing would be measured, so it is an error (it
  // used to print "0 frames" and every metric 0.00).
  CHECK_THROWS_WITH(evaluate_clips(net, {&tiny}, req), Catch::Contains("tiny (24 frames)"));
  CHECK_THROWS_WITH(evaluate_clips(net, {&tiny}, req), Catch::Contains("no clip is long enough"));
  // Among longer clips a short one is skipped and reported.
  req.max_frames = 5;
  const EvalReport r = evaluate_clips(net, {&good, &tiny}, req);
  CHECK(r.frames == 5);
  CHECK(r.skipped == std::vector<std::string>{"tiny"});
  CHECK(format_report(r).find("not evaluated: tiny") != std::string::npos);
  calls = 0;
  // A clip at another rate than the model's.
  data::Clip slow = data::resample_clip(good, 30);
  req.model_fps = 60;
  CHECK_THROWS_WITH(evaluate_clips(net, {&good, &slow}, req), Catch::Contains("is at 30 Hz, the model was trained at 60 Hz"));
  CHECK(calls == 0);
  // --calib on clips without calibration poses fails before the first evaluation.
  data::Clip nocal = good;
  nocal.calib_positions.clear(), nocal.calib_orientations.clear();
  nocal.name = "nocal";
  req.calib = &cm;
  CHECK_THROWS_WITH(evaluate_clips(net, {&good, &nocal}, req), Catch::Contains("'nocal' has no calibration poses"));
  CHECK(calls == 0);
  // A test-time perturbation of the tracker input changes the result, the same for the same seed.
  req.calib = nullptr;
  req.max_frames = 20;
  const EvalReport clean = evaluate_clips(net, {&good}, req);
  req.perturb = data::parse_perturbation("pos_noise=0.01,wrist_offset=0.1");
  const EvalReport p1 = evaluate_clips(net, {&good}, req), p2 = evaluate_clips(net, {&good}, req);
  CHECK(p1.blend.mjpe != clean.blend.mjpe);
  CHECK(p1.blend.mjpe == p2.blend.mjpe);
  req.perturb_seed = 2;
  CHECK(evaluate_clips(net, {&good}, req).blend.mjpe != p1.blend.mjpe);
  req.perturb = {};
  // A model of the old body convention is refused (divaeval passes the checkpoint's).
  req.body_convention = 1;
  CHECK_THROWS_WITH(evaluate_clips(net, {&good}, req), Catch::Contains("trained in body convention 1"));
  req.body_convention = model::kBodyConvention;
  CHECK_NOTHROW(evaluate_clips(net, {&good}, req));
  // Partial-body clips are named in the report.
  data::Clip partial = good;
  partial.partial_body = true;
  partial.name = "upper_only";
  req.calib = nullptr;
  CHECK(format_report(evaluate_clips(net, {&partial}, req)).find("partial-body clips") != std::string::npos);
  fs::remove_all(dir);
}

// The model in models/ (scripts/train_shipped.sh): it loads, it is trained, its report is
// beside it, and on a subject it has never seen it beats the mean pose by at least 2x in
// MJPE (its held-out report says 2.2x).
TEST_CASE("shipped model: trained, reported, and well ahead of the mean pose on a new subject", "[report][shipped]") {
  const std::string path = std::string(DIVA_SOURCE_DIR) + "/models/divatrack.h5";
  REQUIRE(fs::exists(path));
  CHECK(fs::file_size(path) < 50u * 1024 * 1024);
  CHECK(fs::exists(std::string(DIVA_SOURCE_DIR) + "/models/divatrack_eval.txt"));
  model::LoadedFModel lm = model::load_fmodel(path);
  CHECK(lm.step == TrainConfig::from_checkpoint(path).train.steps);
  REQUIRE(lm.mean_pose.size() == size_t(model::kFullDim));
  nn::Rng rng(2026);
  const data::Subject subj = data::sample_subject("new", rng);
  data::GenClipOptions go;
  go.seconds = 12;
  const data::Clip clip = data::generate_clip(
      subj, {data::Category::Idle, data::Category::Gestures, data::Category::Walk, data::Category::Squat}, 77, go, "new");
  OnlineOptions oo;
  oo.mean_pose = lm.mean_pose;
  oo.features.accel = lm.config.features.accel;
  const OnlineResult r = evaluate_online(*lm.model, {&clip}, oo);
  const Metrics m = r.blend.result(), base = r.baseline.result();
  INFO("MJPE " << m.mjpe << " cm vs the mean pose's " << base.mjpe << " cm");
  CHECK(m.frames > 600);
  CHECK(2.0 * m.mjpe < base.mjpe);
  CHECK(m.contact_acc > 60.0);
}
