#pragma once
// The options of a model's input features: part of the model (a checkpoint's config stores
// them, and training, evaluation and the runtime build the features the same way from
// them); the data layer computes the features (data/features.h).
#include <string>

namespace diva::model {

// Where the acceleration channels of the input come from (the Table 7 ablation).
enum class AccelSource {
  Imu,         // the IMU free acceleration (the paper's input)
  FiniteDiff,  // finite difference of the tracker's linear velocity, (v_t - v_{t-1}) fps
  None,        // zero
};
const char* accel_source_name(AccelSource a);  // "imu", "finite_diff", "none"
AccelSource parse_accel_source(const std::string& s);  // throws naming the accepted values

struct FeatureOptions {
  double traj_min_disp = 0.05;  // m over the window, eps above
  // false: R_traj is the paper's d / |d| however small d is (§3.2; for d = 0 exactly, where
  // it is undefined, R_proj's forward), with no fallback.
  bool traj_fallback = true;
  AccelSource accel = AccelSource::Imu;
};

}  // namespace diva::model
