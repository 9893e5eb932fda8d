#include "data/quality.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <set>
#include <sstream>

namespace diva::data {

using model::kNumSegments;

namespace {

// Centered moving average of a (T, 3) signal over `w` frames (edges use what exists).
std::vector<Vec3> moving_average(const std::vector<Vec3>& x, int w) {
  const int64_t T = int64_t(x.size());
  std::vector<Vec3> prefix(size_t(T) + 1, Vec3::Zero()), out(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) prefix[size_t(t) + 1] = prefix[size_t(t)] + x[size_t(t)];
  for (int64_t t = 0; t < T; ++t) {
    const int64_t a = std::max<int64_t>(0, t - w / 2), b = std::min<int64_t>(T, t + w / 2 + 1);
    out[size_t(t)] = (prefix[size_t(b)] - prefix[size_t(a)]) / double(b - a);
  }
  return out;
}

}  // namespace

ClipQuality clip_quality(const Clip& c) {
  ClipQuality q;
  const int64_t T = c.frames;
  const auto& par = model::segment_parents();
  q.min_foot_height = 1e9;
  const int foot_seg[2][2] = {{model::LeftFoot, model::LeftToe}, {model::RightFoot, model::RightToe}};
  for (int64_t t = 0; t < T; ++t) {
    for (int j = 1; j < kNumSegments; ++j) {
      const double l = (c.pos(t, j) - c.pos(t, par[j])).norm();
      q.max_bone_error = std::max(q.max_bone_error, std::abs(l - c.offsets.row(j).norm()));
    }
    for (int f = 0; f < 2; ++f)
      for (int seg : foot_seg[f]) {
        q.min_foot_height = std::min(q.min_foot_height, c.pos(t, seg).y());
        if (t > 0 && c.contacts[size_t(t) * 2 + f] && c.contacts[size_t(t - 1) * 2 + f])
          q.max_contact_speed = std::max(q.max_contact_speed, (c.pos(t, seg) - c.pos(t - 1, seg)).norm() * c.fps);
      }
  }
  // Low-frequency agreement of the accelerometers with the motion.
  const int w = std::max(3, int(std::lround(0.25 * c.fps)) | 1);
  double err2 = 0, ref2 = 0;
  for (int k = 0; k < 3; ++k) {
    const int s = c.sensor_index(std::string(model::tracker_names()[k]));
    if (s < 0 || T < 3) continue;
    const int seg = model::kTrackerSegments[k];
    std::vector<Vec3> d2(size_t(T), Vec3::Zero()), acc(static_cast<size_t>(T));
    for (int64_t t = 1; t + 1 < T; ++t)
      d2[size_t(t)] = (c.pos(t + 1, seg) - 2 * c.pos(t, seg) + c.pos(t - 1, seg)) * c.fps * c.fps;
    for (int64_t t = 0; t < T; ++t) acc[size_t(t)] = c.acc(t, s);
    const auto ld = moving_average(d2, w), la = moving_average(acc, w);
    for (int64_t t = w; t + w < T; ++t) {  // away from the edges of the averaging
      err2 += (ld[size_t(t)] - la[size_t(t)]).squaredNorm();
      ref2 += ld[size_t(t)].squaredNorm();
    }
  }
  q.acc_lowfreq_rel_error = ref2 > 0 ? std::sqrt(err2 / ref2) : 0.0;
  // Strike transients: high-pass the head acceleration (minus a 5-frame average, which
  // removes what is below ~10 Hz at 60 Hz) and compare energy after strikes to the rest.
  const int hs = c.sensor_index("Head");
  if (hs >= 0 && T > 10) {
    std::vector<Vec3> a(static_cast<size_t>(T));
    for (int64_t t = 0; t < T; ++t) a[size_t(t)] = c.acc(t, hs);
    const int box = std::max(3, int(std::lround(5 * c.fps / 60.0)) | 1);
    const auto low = moving_average(a, box);
    std::vector<char> after(size_t(T), 0);
    const int64_t span = std::max<int64_t>(1, std::lround(0.1 * c.fps));
    for (int64_t t = 1; t < T; ++t)
      for (int f = 0; f < 2; ++f)
        if (c.contacts[size_t(t) * 2 + f] && !c.contacts[size_t(t - 1) * 2 + f]) {
          ++q.strikes;
          for (int64_t u = t; u < std::min(T, t + span); ++u) after[size_t(u)] = 1;
        }
    double e_in = 0, e_out = 0;
    int64_t n_in = 0, n_out = 0;
    for (int64_t t = box; t + box < T; ++t) {
      const double e = (a[size_t(t)] - low[size_t(t)]).squaredNorm();
      if (after[size_t(t)]) e_in += e, ++n_in;
      else e_out += e, ++n_out;
    }
    if (n_in > 0 && n_out > 0 && e_out > 0) q.strike_energy_ratio = (e_in / n_in) / (e_out / n_out);
  }
  return q;
}

ClipSummary summarize_clip(const Clip& c) {
  ClipSummary s;
  s.name = c.name, s.subject = c.subject_id, s.source = c.source;
  s.frames = c.frames, s.fps = c.fps, s.seconds = clip_duration(c), s.height_m = c.subject_height;
  s.acc_derived = c.acc_derived, s.contacts_derived = c.contacts_derived, s.calibration = c.has_calibration();
  s.partial_body = c.partial_body;
  for (int64_t t = 0; t < c.frames; ++t) {
    for (int f = 0; f < 2; ++f) s.contact_ratio[f] += c.contacts[size_t(t) * 2 + f];
    s.category_seconds[c.category_names[size_t(c.category[size_t(t)])]] += 1.0 / c.fps;
  }
  for (int f = 0; f < 2; ++f) s.contact_ratio[f] /= double(std::max<int64_t>(c.frames, 1));
  for (int k = 0; k < 3; ++k) {
    const int si = c.sensor_index(std::string(model::tracker_names()[k]));
    if (si < 0) continue;
    double sum = 0;
    for (int64_t t = 0; t < c.frames; ++t) {
      sum += c.acc(t, si).squaredNorm();
      s.acc_peak[k] = std::max(s.acc_peak[k], c.acc(t, si).norm());
    }
    s.acc_rms[k] = std::sqrt(sum / double(std::max<int64_t>(c.frames, 1)));
  }
  return s;
}

const AccRange& headset_acc_range(int tracker) {
  static const AccRange head{0.02, 10.0, 157.0}, hand{0.02, 30.0, 157.0};
  return tracker == 0 ? head : hand;
}

std::vector<std::string> acc_range_flags(const ClipSummary& s) {
  std::vector<std::string> out;
  char b[200];
  for (int k = 0; k < 3; ++k) {
    const AccRange& r = headset_acc_range(k);
    const char* who = model::tracker_names()[size_t(k)].data();
    if (s.acc_rms[k] > r.rms_max || s.acc_rms[k] < r.rms_min) {
      std::snprintf(b, sizeof b, "%s acceleration RMS %.2f m/s^2 is outside a headset IMU's range [%.2f, %.1f]%s", who,
                    s.acc_rms[k], r.rms_min, r.rms_max, s.acc_derived ? " (derived from positions: noisy positions?)" : "");
      out.push_back(b);
    }
    if (s.acc_peak[k] > r.peak_max) {
      std::snprintf(b, sizeof b, "%s acceleration peaks at %.1f m/s^2, beyond an IMU's +-16 g (%.0f)", who, s.acc_peak[k],
                    r.peak_max);
      out.push_back(b);
    }
  }
  return out;
}

std::string format_summary(const ClipSummary& s) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(2);
  o << s.name << " (" << s.source << "): subject " << s.subject << ", height " << s.height_m * 100 << " cm\n";
  o << "  frames " << s.frames << " at " << s.fps << " Hz = " << s.seconds << " s\n";
  o << "  contact ratio left " << s.contact_ratio[0] << ", right " << s.contact_ratio[1]
    << (s.contacts_derived ? " (derived from foot height and speed)" : "") << "\n";
  o << "  acceleration RMS head " << s.acc_rms[0] << ", left hand " << s.acc_rms[1] << ", right hand "
    << s.acc_rms[2] << " m/s^2 (peaks " << s.acc_peak[0] << ", " << s.acc_peak[1] << ", " << s.acc_peak[2] << ")"
    << (s.acc_derived ? " (derived from positions)" : "") << "\n";
  for (const std::string& f : acc_range_flags(s)) o << "  FLAG: " << f << "\n";
  if (s.partial_body)
    o << "  partial body: imported from an UpperBody/LowerBody MVN configuration with --allow-partial; the missing "
         "half is not ground truth\n";
  o << "  calibration poses: " << (s.calibration ? "yes" : "no") << "\n  categories:";
  for (const auto& [k, v] : s.category_seconds) o << " " << k << " " << v << " s;";
  o << "\n";
  return o.str();
}

std::string format_dataset_summary(const std::vector<ClipSummary>& clips, const std::vector<std::string>& splits) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(2);
  std::map<std::string, double> cats, split_sec;
  std::map<std::string, double> heights;  // subject -> height
  std::map<std::string, std::set<std::string>> split_subjects;
  double sec = 0, contact = 0, acc[3] = {0, 0, 0};
  int64_t frames = 0;
  for (size_t i = 0; i < clips.size(); ++i) {
    const auto& s = clips[i];
    frames += s.frames, sec += s.seconds;
    contact += 0.5 * (s.contact_ratio[0] + s.contact_ratio[1]) * s.frames;
    for (int k = 0; k < 3; ++k) acc[k] += s.acc_rms[k] * s.acc_rms[k] * s.frames;
    for (const auto& [k, v] : s.category_seconds) cats[k] += v;
    heights[s.subject] = s.height_m;
    const std::string sp = i < splits.size() ? splits[i] : "all";
    split_sec[sp] += s.seconds;
    split_subjects[sp].insert(s.subject);
  }
  o << clips.size() << " clips, " << frames << " frames, " << sec / 60.0 << " min\n";
  int partial = 0;
  for (const auto& s : clips) {
    partial += s.partial_body;
    for (const std::string& f : acc_range_flags(s)) o << "  FLAG " << s.name << ": " << f << "\n";
  }
  if (partial) o << "  " << partial << " partial-body clips (imported with --allow-partial)\n";
  for (const auto& [sp, v] : split_sec)
    o << "  " << sp << ": " << v / 60.0 << " min, " << split_subjects[sp].size() << " subjects\n";
  o << "  contact ratio " << (frames ? contact / frames : 0.0) << "\n";
  o << "  acceleration RMS head " << std::sqrt(acc[0] / std::max<int64_t>(frames, 1)) << ", left hand "
    << std::sqrt(acc[1] / std::max<int64_t>(frames, 1)) << ", right hand "
    << std::sqrt(acc[2] / std::max<int64_t>(frames, 1)) << " m/s^2\n";
  double hmin = 1e9, hmax = 0, hsum = 0;
  for (const auto& [k, h] : heights) hmin = std::min(hmin, h), hmax = std::max(hmax, h), hsum += h;
  o << "  subjects " << heights.size() << ", height " << hmin * 100 << " - " << hmax * 100 << " cm, mean "
    << (heights.empty() ? 0.0 : hsum / double(heights.size()) * 100) << " cm\n";
  o << "  categories (" << cats.size() << "):";
  for (const auto& [k, v] : cats) o << " " << k << " " << v / 60.0 << " min;";
  o << "\n";
  return o.str();
}

}  // namespace diva::data
