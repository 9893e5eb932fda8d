#include "train/data_source.h"

#include <filesystem>

#include "data/synth.h"
#include "train/evaluate.h"
#include "train/metrics.h"

namespace diva::train {

namespace fs = std::filesystem;

std::string ensure_dataset(const DataConfig& d, const LogFn& log) {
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
  log("data: generating " + format_number("%.2f", d.gen_hours) + " h of synthetic Xsens motion, " +
      std::to_string(d.gen_subjects) + " subjects, into " + dir);
  data::GenSummary s = data::generate_dataset(dir, g);
  log("data: " + std::to_string(s.clips.size()) + " clips, " + format_number("%.0f", s.seconds_of_motion) +
      " s of motion in " + format_number("%.1f", s.wall_seconds) + " s");
  return dir;
}

DataSource::DataSource(const TrainConfig& cfg, const LogFn& log, bool validation)
    : cfg_(cfg), dir_(ensure_dataset(cfg.data, log)) {
  train_ = data::load_split(dir_, "train");
  if (validation) {
    try {
      val_ = data::load_split(dir_, "val");
    } catch (const Error&) {
      log("data: no validation split; validation is skipped");
    }
  }
  data::WindowOptions wo;
  wo.stride = cfg.data.stride;
  wo.features = cfg.model.features;
  wo.augment = cfg.augment;
  ds_ = std::make_unique<data::WindowDataset>(train_, wo);
  if (cfg.augment.any()) log("data: augmenting the tracker input per window: " + cfg.augment.describe());
  DIVA_CHECK(ds_->size() >= cfg.train.batch, "training set has ", ds_->size(), " windows, fewer than one batch of ",
             cfg.train.batch);
  log("data: " + std::to_string(train_.size()) + " training clips, " + std::to_string(ds_->size()) + " windows; " +
      std::to_string(val_.size()) + " validation clips");
  sampler_ = std::make_unique<data::BatchSampler>(*ds_, cfg.train.batch, cfg.train.seed + 7);
}

void DataSource::normalise(model::FModel& net) const {
  const data::NormStats ns = ds_->compute_stats(cfg_.data.norm_windows, cfg_.train.seed + 3);
  auto t81 = [](const std::vector<float>& v) { return nn::Tensor::from_vector(v, {data::kFeatureDim}); };
  net.set_normalization(t81(ns.mean_proj), t81(ns.std_proj), t81(ns.mean_traj), t81(ns.std_traj));
}

std::vector<float> DataSource::mean_pose() const {
  return mean_last_frame_pose(train_, cfg_.data.norm_windows, cfg_.train.seed + 5);
}

void DataSource::start_at(int64_t step) {
  sampler_ = std::make_unique<data::BatchSampler>(*ds_, cfg_.train.batch, cfg_.train.seed + 7);
  sampler_->skip(step);
}

void DataSource::next(data::Batch& b) { sampler_->next(b); }

data::BatchSampler::BatchDraw DataSource::draw() { return sampler_->draw(); }

void DataSource::fill(const data::BatchSampler::BatchDraw& d, int64_t first, int64_t n, data::Batch& b) const {
  sampler_->fill(d, first, n, b);
}

nn::Tensor DataSource::offsets(const data::Batch& b) const {
  nn::Tensor t = nn::Tensor::empty({b.size, model::kNumSegments, 3});
  for (int64_t i = 0; i < b.size; ++i) {
    const model::Offsets& o = train_[size_t(b.clip[size_t(i)])].offsets;
    float* d = t.data<float>() + i * model::kNumSegments * 3;
    for (int j = 0; j < model::kNumSegments; ++j)
      for (int k = 0; k < 3; ++k) d[j * 3 + k] = float(o(j, k));
  }
  return t;
}

}  // namespace diva::train
