#include "train/model_io.h"

#include <cmath>

#include "nn/checkpoint.h"

namespace diva::train {

LoadedFModel load_fmodel(const h5::File& f) {
  nn::check_checkpoint_format(f);
  DIVA_CHECK(f.has_attr("/", "model_type") && f.attr_string("/", "model_type") == "FModel", f.path(),
             ": not an F-Model checkpoint (model_type '",
             f.has_attr("/", "model_type") ? f.attr_string("/", "model_type") : std::string("?"), "')");
  LoadedFModel out;
  out.config = TrainConfig::from_toml(Toml::parse(f.attr_string("/", "config"), f.path() + " (stored config)"));
  nn::Rng rng(out.config.train.seed);
  out.model = std::make_unique<model::FModel>(out.config.net, rng);
  out.step = nn::load_checkpoint(f, *out.model).step;
  if (f.is_dataset("train/mean_pose")) out.mean_pose = f.read<float>("train/mean_pose", {model::kFullDim});
  if (f.exists("train") && f.has_attr("train", "fps")) {
    out.fps = f.attr_double("train", "fps");
    out.fps_recorded = true;
    DIVA_CHECK(std::isfinite(out.fps) && out.fps > 0, f.path(), ": /train fps = ", out.fps, ", expected a positive rate");
  }
  out.model->eval();
  return out;
}

void write_training_meta(h5::File& f, double fps) {
  DIVA_CHECK(std::isfinite(fps) && fps > 0, "write_training_meta: frame rate ", fps);
  if (!f.exists("train")) f.create_group("train");
  f.set_attr("train", "fps", fps);
}

LoadedFModel load_fmodel(const std::string& path) { return load_fmodel(h5::File::open(path)); }

LoadedCalib load_calib(const std::string& path) { return load_calib(h5::File::open(path)); }

LoadedCalib load_calib(const h5::File& f) {
  nn::check_checkpoint_format(f);
  DIVA_CHECK(f.has_attr("/", "model_type") && f.attr_string("/", "model_type") == "CalibModel", f.path(),
             ": not a calibration-model checkpoint (train one with divatrain calib)");
  LoadedCalib out;
  out.config = TrainConfig::from_toml(Toml::parse(f.attr_string("/", "config"), f.path() + " (stored config)"));
  nn::Rng rng(1);
  out.model = std::make_unique<model::CalibModel>(out.config.calib.hidden, rng);
  nn::load_checkpoint(f, *out.model);
  out.model->eval();
  return out;
}

}  // namespace diva::train
