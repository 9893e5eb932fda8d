#pragma once
// How far two datasets are apart (`divadata compare A B`, issue 13): the distributions a
// model's input and output depend on, measured from the clips themselves, so a user can
// see how far real recordings are from generated data. Every quantity is computed from
// positions and contacts only (no orientation), so it does not depend on a body
// convention and is the same for any source.
#include <string>
#include <vector>

#include "data/clip.h"

namespace diva::data {

// The samples of every quantity over a set of clips.
struct DatasetStats {
  int clips = 0;
  double seconds = 0;
  // Name, unit and samples of each quantity, in a fixed order:
  //   pelvis_speed, head_speed (horizontal, m/s, per frame, over 0.1 s);
  //   acc_rms_head, acc_rms_left_hand, acc_rms_right_hand (m/s^2, per 1 s window);
  //   step_frequency (steps/s, per 2 s window in which the pelvis moves faster than
  //   0.3 m/s: contact onsets of both feet / 2 s);
  //   knee, elbow (deg, per frame and side: 180 = straight), hip (deg: the angle between
  //   the trunk and the thigh, 180 = upright), shoulder (deg: between the trunk's down
  //   direction and the upper arm, 0 = arms down, 90 = T-pose), trunk_lean (deg from the
  //   vertical, pelvis to neck);
  //   contact_ratio (fraction of foot-frames in contact, per 1 s window).
  struct Quantity {
    std::string name, unit;
    std::vector<double> samples;
  };
  std::vector<Quantity> quantities;
};
DatasetStats dataset_stats(const std::vector<const Clip*>& clips);

struct ComparisonRow {
  std::string name, unit;
  double a[3] = {0, 0, 0}, b[3] = {0, 0, 0};  // 5th, 50th, 95th percentiles
  // Wasserstein-1 (earth mover's) distance between the two distributions, in the unit,
  // and divided by the pooled standard deviation (scale-free: 0 identical, ~1 far apart).
  double w1 = 0, w1_rel = 0;
  bool empty = false;  // one side has no sample (no locomotion for a step frequency, say)
};
struct Comparison {
  std::vector<ComparisonRow> rows;
  double mean_w1_rel = 0;  // over the rows both sides have
};
Comparison compare_datasets(const DatasetStats& a, const DatasetStats& b);
std::string format_comparison(const Comparison& c, const std::string& name_a, const std::string& name_b,
                              const DatasetStats& a, const DatasetStats& b);

// Wasserstein-1 between two samples (any sizes): the area between their quantile functions.
double wasserstein1(std::vector<double> a, std::vector<double> b);
// Percentile p in [0, 100] (linear between order statistics); NaN when empty.
double percentile(std::vector<double> v, double p);

}  // namespace diva::data
