#pragma once
// Rebuilding trained models from checkpoints: a checkpoint stores its resolved config, so
// the file alone determines the architecture.
#include <memory>
#include <string>

#include "model/networks.h"
#include "nn/hdf5.h"
#include "train/config.h"

namespace diva::train {

struct LoadedFModel {
  std::unique_ptr<model::FModel> model;
  TrainConfig config;
  int64_t step = 0;
  std::vector<float> mean_pose;  // (207) training mean pose, empty when absent
  // The frame rate of the training data (attribute /train fps). Checkpoints written
  // before it was stored were all trained on 60 Hz data: 60, with fps_recorded false.
  double fps = 60.0;
  bool fps_recorded = false;
};

// What a checkpoint records about the data it was trained on (read by load_fmodel):
// the training frame rate, written as attributes of /train.
void write_training_meta(h5::File& f, double fps);

// Builds the F-Model described by the checkpoint's config and loads its weights (strict).
LoadedFModel load_fmodel(const h5::File& f);
LoadedFModel load_fmodel(const std::string& path);

struct LoadedCalib {
  std::unique_ptr<model::CalibModel> model;
  TrainConfig config;
};
LoadedCalib load_calib(const h5::File& f);
LoadedCalib load_calib(const std::string& path);

}  // namespace diva::train
