#pragma once
// Gait-coherence checks of motion clips (issue 14): whether arm swing, pelvis sway, strike
// transients, kick counter-motion, head yaw and jump accelerations behave as in real human
// motion. Every measure uses only what a recording has too (positions, orientations,
// contacts, free accelerations, category labels by name), so the same table can be run on
// converted Xsens recordings. `divadata inspect --quality` prints it.
#include <string>
#include <vector>

#include "data/clip.h"

namespace diva::data {

struct GaitCheck {
  std::string name;       // e.g. "arm_leg_antiphase_mean"
  std::string what;       // one line: what is measured, over what
  double value = 0;       // the measure (units in `what`)
  double threshold = 0;
  bool at_most = true;    // pass when value <= threshold (false: value >= threshold)
  int64_t count = 0;      // segments, strikes or frames the value is measured over
  bool applies() const { return count > 0; }
  bool pass() const { return !applies() || (at_most ? value <= threshold : value >= threshold); }
};

// The checks over a set of clips (each clip's segments of the relevant categories pooled).
// A check whose category is absent has count 0: it is reported as "n/a" and does not fail.
std::vector<GaitCheck> gait_quality(const std::vector<const Clip*>& clips);
// The table, one line per check: name, value, threshold, count, PASS / FAIL / n/a.
std::string format_gait_quality(const std::vector<GaitCheck>& checks);
bool gait_quality_passes(const std::vector<GaitCheck>& checks);

}  // namespace diva::data
