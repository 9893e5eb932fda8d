#pragma once
// Shared by the runtime tests: the untrained fixtures CMake generates, a generated clip,
// and pose comparisons.
#include <cmath>
#include <string>
#include <vector>

#include "data/clip.h"
#include "data/synth.h"
#include "runtime/tracker.h"

namespace diva::test {

inline std::string untrained_checkpoint() { return DIVA_UNTRAINED_CHECKPOINT; }
inline std::string untrained_calib() { return DIVA_UNTRAINED_CALIB; }
// The slimmed copy diva_embed_weights() compiled into test_runtime.
inline std::string embedded_checkpoint_file() { return std::string(DIVA_BINARY_DIR) + "/embedded/test_runtime/untrained_ci.h5"; }

// A few seconds of generated motion (walk, squat, turn), with calibration poses.
inline const data::Clip& runtime_clip() {
  static const data::Clip clip = [] {
    nn::Rng rng(11);
    const data::Subject s = data::sample_subject("s07", rng);
    data::GenClipOptions go;
    go.seconds = 3.5;
    return data::generate_clip(s, {data::Category::Walk, data::Category::Squat, data::Category::TurnInPlace}, 21, go,
                               "runtime");
  }();
  return clip;
}

inline bool pose_finite(const TrackerPose& p) {
  for (const JointTransform& j : p.joint) {
    for (double v : j.position)
      if (!std::isfinite(v)) return false;
    for (double v : j.rotation)
      if (!std::isfinite(v)) return false;
  }
  return std::isfinite(p.contact[0]) && std::isfinite(p.contact[1]) && std::isfinite(p.time);
}

inline double quat_norm(const JointTransform& j) {
  return std::sqrt(j.rotation[0] * j.rotation[0] + j.rotation[1] * j.rotation[1] + j.rotation[2] * j.rotation[2] +
                   j.rotation[3] * j.rotation[3]);
}

}  // namespace diva::test
