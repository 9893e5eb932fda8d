#pragma once
// Rebuilding trained models from checkpoints: a checkpoint stores its resolved config, so
// the file alone determines the architecture. Only the model's part of that config is read
// here (model::ModelConfig); the trainer reads all of it (train::TrainConfig::from_checkpoint).
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "model/model_config.h"
#include "model/networks.h"
#include "nn/hdf5.h"
#include "nn/toml.h"

namespace diva::model {

struct LoadedFModel {
  std::unique_ptr<FModel> model;
  ModelConfig config;  // the stored config's model keys
  int64_t step = 0;
  std::vector<float> mean_pose;  // (207) training mean pose, empty when absent
  // The frame rate of the training data (attribute /train fps). Checkpoints written
  // before it was stored were all trained on 60 Hz data: 60, with fps_recorded false.
  double fps = 60.0;
  bool fps_recorded = false;
  // The body convention of its training data (model/skeleton.h; attribute /train
  // body_convention). Absent: 1, the arms-down frames before issue 13. Only a model of
  // the current convention fits today's clips and trackers (check_model_convention).
  int body_convention = 1;
};

// What a checkpoint records about the data it was trained on (read by load_fmodel): the
// training frame rate and the current body convention, attributes of /train.
void write_training_meta(h5::File& f, double fps, int body_convention = kBodyConvention);
// Throws, naming `what` and how to retrain, unless a model (F-Model or calibration MLP)
// was trained in the current body convention.
void check_model_convention(int convention, const std::string& what,
                            const std::string& retrain = "scripts/train_shipped.sh for the shipped model");

// The config a checkpoint stores (attribute /config), parsed: its errors name
// "<path> (stored config):<line>". load_fmodel and load_calib read its model keys,
// train::TrainConfig::from_checkpoint all of it.
nn::Toml stored_config(const h5::File& f);

// Builds the F-Model described by the checkpoint's config and loads its weights (strict).
// The stored config's model keys are read strictly (a wrong type or value is an error
// naming the checkpoint, the key and what it must be); the trainer's keys are not read.
LoadedFModel load_fmodel(const h5::File& f);
LoadedFModel load_fmodel(const std::string& path);

struct LoadedCalib {
  std::unique_ptr<CalibModel> model;
  ModelConfig config;  // the stored config's model keys (calib_hidden builds it)
};
// The body convention a calibration model's offsets are in, attribute /train
// body_convention of its checkpoint (divatrain calib, diva_embedtool random-calib).
// load_calib refuses another than the current one: its skeletons would put the arms of
// the older convention into today's frames.
void write_calib_meta(h5::File& f, int body_convention = kBodyConvention);
LoadedCalib load_calib(const h5::File& f);
LoadedCalib load_calib(const std::string& path);

}  // namespace diva::model
