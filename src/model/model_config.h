#pragma once
// The model part of a config: what a checkpoint's stored config says about the model
// itself, and all that loading and running one needs: its architecture (NetOptions), its
// input features, whether its L-Models see contacts, and the calibration MLP's width. The
// trainer's config (train::TrainConfig) contains it as `model`; the TOML keys keep their
// sections (name, [model], cvae.use_contacts, data.accel, data.traj_fallback, calib.hidden).
//
// Its keys are a table (nn/config_key.h) defined here once; the trainer's table lifts them.
#include <cstdint>
#include <string>
#include <vector>

#include "model/inputs.h"
#include "model/networks.h"
#include "nn/config_key.h"
#include "nn/toml.h"

namespace diva::model {

struct ModelConfig {
  std::string name = "paper";  // the config's label (top-level key `name`): logs, TrackerInfo
  NetOptions net;              // [model]; net.frames is the data layer's window, not a key
  // cvae.use_contacts: false feeds zero contacts in the L-Models' condition (Table 6).
  bool use_contacts = true;
  // data.accel, data.traj_fallback: training, evaluation and the runtime build the
  // features the same way from them.
  FeatureOptions features;
  int64_t calib_hidden = 256;  // calib.hidden: the calibration MLP's hidden width (§3.3)

  // Reads the model's keys of a config (a stored one, or a file); any other key (the
  // trainer's) is left unread. A wrong type, a value a key does not allow or a rule
  // between keys that does not hold is an error naming t's file and line, the key, what
  // it must be and what it is.
  static ModelConfig from_toml(const nn::Toml& t);
};

// The model's keys: name, [model], cvae.use_contacts, data.accel, data.traj_fallback,
// calib.hidden, and last the legacy keys (model.frames, model.blend_residual).
const std::vector<nn::ConfigKey<ModelConfig>>& model_config_keys();
// The model key of this name; throws naming it when there is none.
const nn::ConfigKey<ModelConfig>& model_config_key(const std::string& name);

}  // namespace diva::model
