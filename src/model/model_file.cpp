#include "model/model_file.h"

#include <cmath>

#include "nn/checkpoint.h"

namespace diva::model {

namespace {
// A checkpoint holds every parameter (at least 4 bytes each): a stored config whose model
// needs more than the file has is refused before the model is built.
void check_model_fits(const h5::File& f, double min_parameters) {
  DIVA_CHECK(min_parameters * 4 <= double(f.size()), f.path(), ": the stored config describes a model of at least ",
             min_parameters, " parameters, more than the ", f.size(), "-byte file can hold");
}
}  // namespace

nn::Toml stored_config(const h5::File& f) {
  DIVA_CHECK(f.has_attr("/", "config"), f.path(), ": no stored config (attribute /config)");
  return nn::Toml::parse(f.attr_string("/", "config"), f.path() + " (stored config)");
}

LoadedFModel load_fmodel(const h5::File& f) {
  nn::check_checkpoint_format(f);
  DIVA_CHECK(f.has_attr("/", "model_type") && f.attr_string("/", "model_type") == "FModel", f.path(),
             ": not an F-Model checkpoint (model_type '",
             f.has_attr("/", "model_type") ? f.attr_string("/", "model_type") : std::string("?"), "')");
  LoadedFModel out;
  out.config = ModelConfig::from_toml(stored_config(f));
  check_model_fits(f, min_parameters(out.config.net));
  nn::Rng rng(1);  // the initial weights are all replaced by the file's (load_checkpoint is strict)
  out.model = std::make_unique<FModel>(out.config.net, rng);
  out.step = nn::load_checkpoint(f, *out.model).step;
  DIVA_CHECK(out.step >= 0, f.path(), ": step ", out.step, " is negative");
  // The stored statistics divide the inputs: set_normalization's checks (positive stds).
  FModel& m = *out.model;
  try {
    m.set_normalization(m.mean_proj.clone(), m.std_proj.clone(), m.mean_traj.clone(), m.std_traj.clone());
  } catch (const Error& e) {
    DIVA_FAIL(f.path(), ": the stored input statistics are unusable: ", e.what());
  }
  if (f.is_dataset("train/mean_pose")) out.mean_pose = f.read<float>("train/mean_pose", {kFullDim});
  if (f.exists("train") && f.has_attr("train", "fps")) {
    out.fps = f.attr_double("train", "fps");
    out.fps_recorded = true;
    DIVA_CHECK(std::isfinite(out.fps) && out.fps > 0 && out.fps <= 10000, f.path(), ": attribute /train fps = ", out.fps,
               " Hz, expected the training data's frame rate in (0, 10000] (a clip's range)");
  }
  if (f.exists("train") && f.has_attr("train", "body_convention"))
    out.body_convention = int(f.attr_int("train", "body_convention"));
  out.model->eval();
  return out;
}

void write_training_meta(h5::File& f, double fps, int body_convention) {
  DIVA_CHECK(std::isfinite(fps) && fps > 0 && fps <= 10000, "write_training_meta: frame rate ", fps,
             " Hz, expected (0, 10000]");
  if (!f.exists("train")) f.create_group("train");
  f.set_attr("train", "fps", fps);
  f.set_attr("train", "body_convention", int64_t(body_convention));
}

void write_calib_meta(h5::File& f, int body_convention) {
  if (!f.exists("train")) f.create_group("train");
  f.set_attr("train", "body_convention", int64_t(body_convention));
}

void check_model_convention(int convention, const std::string& what, const std::string& retrain) {
  DIVA_CHECK(convention == kBodyConvention, what, ": the model was trained in body convention ", convention,
             " (arms-down segment frames, before MVN v4's); today's clips and trackers use convention ",
             kBodyConvention, " (docs/FORMAT.md): retrain it (", retrain, ")");
}

LoadedFModel load_fmodel(const std::string& path) { return load_fmodel(h5::File::open(path)); }

LoadedCalib load_calib(const std::string& path) { return load_calib(h5::File::open(path)); }

LoadedCalib load_calib(const h5::File& f) {
  nn::check_checkpoint_format(f);
  DIVA_CHECK(f.has_attr("/", "model_type") && f.attr_string("/", "model_type") == "CalibModel", f.path(),
             ": not a calibration-model checkpoint (train one with divatrain calib)");
  LoadedCalib out;
  out.config = ModelConfig::from_toml(stored_config(f));
  const int64_t convention =
      f.exists("train") && f.has_attr("train", "body_convention") ? f.attr_int("train", "body_convention") : 1;
  check_model_convention(int(convention), f.path() + " (calibration model)", "divatrain calib");
  check_model_fits(f, min_calib_parameters(out.config.calib_hidden));
  nn::Rng rng(1);
  out.model = std::make_unique<CalibModel>(out.config.calib_hidden, rng);
  nn::load_checkpoint(f, *out.model);
  out.model->eval();
  return out;
}

}  // namespace diva::model
