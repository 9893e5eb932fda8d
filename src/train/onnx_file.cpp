#include "train/onnx_file.h"

#include <cstdio>

#include "model/model_file.h"
#include "model/onnx_export.h"
#include "nn/file_io.h"
#include "train/config.h"

namespace diva::train {

OnnxFileSummary export_onnx_file(const std::string& checkpoint, const std::string& out) {
  const model::LoadedFModel lm = model::load_fmodel(checkpoint);
  model::OnnxExportOptions o;
  o.use_contacts = lm.config.use_contacts;
  o.info.producer_version = DIVA_VERSION;
  o.info.doc = "DivaTrack F-Model (Yang et al., EG 2024) per-window inference, z = 0: see docs/USER_GUIDE.md";
  const model::FeatureOptions features = lm.config.features;
  char fps[32];
  std::snprintf(fps, sizeof fps, "%.17g", lm.fps);
  o.info.metadata = {{"diva.config", TrainConfig::from_checkpoint(checkpoint).to_toml()},
                     {"diva.config_name", lm.config.name},
                     {"diva.step", std::to_string(lm.step)},
                     {"diva.fps", fps},
                     {"diva.features.accel", model::accel_source_name(features.accel)},
                     {"diva.features.traj_min_disp_m", std::to_string(features.traj_min_disp)},
                     {"diva.features.traj_fallback", features.traj_fallback ? "true" : "false"},
                     {"diva.use_contacts", lm.config.use_contacts ? "true" : "false"},
                     {"diva.z", "0"}};
  const model::OnnxExport e = model::export_onnx(*lm.model, o);
  nn::write_file_atomically(out, e.bytes);
  OnnxFileSummary s;
  s.path = out;
  s.config_name = lm.config.name;
  s.bytes = int64_t(e.bytes.size());
  s.nodes = e.nodes;
  s.weights = e.weights;
  s.step = lm.step;
  s.opset = nn::onnx::kOpset;
  return s;
}

}  // namespace diva::train
