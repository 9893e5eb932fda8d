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
  std::map<std::string, double> category_seconds;
  bool acc_derived = false, contacts_derived = false, calibration = false;
};
ClipSummary summarize_clip(const Clip& clip);
// Human-readable lines for one clip, or a whole set of clips (totals, categories, heights).
std::string format_summary(const ClipSummary& s);
std::string format_dataset_summary(const std::vector<ClipSummary>& clips,
                                   const std::vector<std::string>& splits);

}  // namespace diva::data
