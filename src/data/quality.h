#pragma once
// Measurements of a clip: the generator's quality checks (issue 3) and the summary that
// `divadata inspect` prints. Tests assert on the same numbers the tool reports.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "data/clip.h"

namespace diva::data {

struct ClipQuality {
  // Largest speed of a foot (Foot and Toe segments) over consecutive in-contact frames, m/s.
  double max_contact_speed = 0;
  // Largest |bone length - offset length| over all frames and bones, m.
  double max_bone_error = 0;
  // Lowest Foot or Toe segment origin, m (ground at 0).
  double min_foot_height = 0;
  // Trackers' free acceleration vs second differences of their positions, both through a
  // 0.25 s moving average: RMS(difference) / RMS(second differences).
  double acc_lowfreq_rel_error = 0;
  // Mean 10-30 Hz energy of the head acceleration within 100 ms after a heel strike,
  // divided by the mean elsewhere. 0 when the clip has no strike.
  double strike_energy_ratio = 0;
  int64_t strikes = 0;
};
ClipQuality clip_quality(const Clip& clip);

struct ClipSummary {
  std::string name, subject, source;
  int64_t frames = 0;
  double seconds = 0, fps = 0, height_m = 0;
  double contact_ratio[2] = {0, 0};  // fraction of frames in contact, left / right
  double acc_rms[3] = {0, 0, 0};     // head, left hand, right hand, m/s^2
  double acc_peak[3] = {0, 0, 0};    // largest |a| of each tracker, m/s^2
  std::map<std::string, double> category_seconds;
  bool acc_derived = false, contacts_derived = false, calibration = false, partial_body = false;
};
ClipSummary summarize_clip(const Clip& clip);

// Bounds of what a VR headset's and controllers' IMUs report as free acceleration, per
// tracker (head, left hand, right hand): the RMS of a clip and its peak. Consumer IMUs
// saturate at +-16 g (157 m/s^2); a head's RMS beyond 10 m/s^2 (1 g, all the time) or a
// hand's beyond 30 happens in no sustained human motion (our generator: 0.2 idle to 11.6
// for repeated jumps at the head, up to 23 for running hands); an RMS under 0.02 m/s^2 is
// below any IMU's noise: a channel that is zero or missing.
struct AccRange {
  double rms_min, rms_max, peak_max;  // m/s^2
};
const AccRange& headset_acc_range(int tracker);
// One line per tracker whose RMS or peak is outside headset_acc_range (empty: all within).
std::vector<std::string> acc_range_flags(const ClipSummary& s);
// Human-readable lines for one clip, or a whole set of clips (totals, categories, heights).
std::string format_summary(const ClipSummary& s);
std::string format_dataset_summary(const std::vector<ClipSummary>& clips,
                                   const std::vector<std::string>& splits);

}  // namespace diva::data
