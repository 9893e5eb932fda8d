#include "train/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <fstream>
#include <sstream>

#include "data/features.h"
#include "model/model_file.h"
#include "nn/tape.h"
#include "train/evaluate.h"

namespace diva::train {

namespace {
// The clip's ground truth and trackers for the first frames the online protocol predicts
// (max_frames: its limit per clip, -1 none); the predictions are filled in as they come.
ClipTrace start_trace(const data::Clip& c, int64_t trace_frames, int64_t max_frames) {
  ClipTrace t;
  t.name = c.name;
  t.fps = c.fps;
  t.first_predicted = data::kRawWindow - 1;
  int64_t n = std::min(c.frames, trace_frames);
  if (max_frames >= 0) n = std::min(n, t.first_predicted + max_frames);
  t.frames = std::max<int64_t>(0, n);
  const size_t J = model::kNumSegments, F = size_t(t.frames);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  t.gt.resize(F * J * 3);
  t.pred.assign(F * J * 3, nan);
  t.trackers.resize(F * 3 * 7);
  t.gt_contact.resize(F * 2);
  t.pred_contact.assign(F * 2, nan);
  t.category_names = c.category_names;
  t.category.assign(c.category.begin(), c.category.begin() + std::min<int64_t>(t.frames, int64_t(c.category.size())));
  for (size_t f = 0; f < F; ++f) {
    for (size_t i = 0; i < J * 3; ++i) t.gt[f * J * 3 + i] = float(c.positions[f * J * 3 + i]);
    for (size_t k = 0; k < 3; ++k) {
      const int seg = model::kTrackerSegments[k];
      const model::Vec3 p = c.pos(int64_t(f), seg);
      const model::Quat q = c.quat(int64_t(f), seg);
      float* o = &t.trackers[(f * 3 + k) * 7];
      for (int d = 0; d < 3; ++d) o[d] = float(p[d]);
      for (int d = 0; d < 4; ++d) o[3 + d] = float(q[d]);
    }
    for (size_t k = 0; k < 2; ++k) t.gt_contact[f * 2 + k] = c.contacts.empty() ? nan : float(c.contacts[f * 2 + k]);
  }
  return t;
}
}  // namespace

std::string model_label(const model::FModel& m) {
  switch (m.options.arch) {
    case model::Arch::Regress: return "AvatarPoser-style (ours)";
    case model::Arch::AvatarPoser: return "AvatarPoser";
    case model::Arch::DivaTrack: break;
  }
  if (m.options.streams == model::Streams::Proj) return "DivaTrack (R_proj only)";
  if (m.options.streams == model::Streams::Traj) return "DivaTrack (R_traj only)";
  return "DivaTrack";
}

EvalReport evaluate_clips(model::FModel& model, const std::vector<const data::Clip*>& clips, const EvalRequest& req) {
  EvalReport r;
  r.clips = int(clips.size());
  r.sample_z = req.sample_z;
  r.model_label = model_label(model);
  r.oracle_contacts = req.oracle_contacts;
  r.feedback = req.feedback;
  r.oracle_history = req.oracle_history;
  if (req.body_convention != 0) model::check_model_convention(req.body_convention, "evaluate_clips");
  for (const data::Clip* c : clips)
    if (c->partial_body) r.partial_clips.push_back(c->name);
  OnlineOptions oo;
  oo.max_frames = req.max_frames;
  oo.sample_z = req.sample_z;
  oo.seed = req.seed;
  oo.use_contacts = req.use_contacts;
  oo.feedback = req.feedback;
  oo.oracle_contacts = req.oracle_contacts;
  oo.oracle_history = req.oracle_history;
  oo.features = req.features;
  oo.model_fps = req.model_fps;
  oo.perturb = req.perturb;
  oo.perturb_seed = req.perturb_seed;
  oo.mean_pose = req.mean_pose;
  // The predicted skeletons first: a clip without calibration poses stops here, before
  // minutes of evaluation.
  OnlineOptions oc = oo;
  if (req.calib) {
    oc.mean_pose.clear();
    double err = 0;
    int n = 0;
    for (const data::Clip* c : clips) {
      oc.skeletons.push_back(data::predict_skeleton(*req.calib, *c));
      for (int j = 1; j < model::kNumSegments; ++j, ++n)
        err += std::abs(oc.skeletons.back().row(j).norm() - c->offsets.row(j).norm()) * 100.0;
    }
    r.calib_bone_error_cm = err / std::max(n, 1);
  }
  if (req.progress) oo.on_clip_done = [&](int d, int n) { req.progress("ground-truth skeleton", d, n); };
  if (req.trace_clip >= 0) {
    DIVA_CHECK(req.trace_clip < int(clips.size()), "evaluate_clips: trace clip ", req.trace_clip, " of ", clips.size(),
               " clips");
    r.trace = start_trace(*clips[size_t(req.trace_clip)], req.trace_frames, req.max_frames);
    ClipTrace& tr = r.trace;
    oo.on_frame = [&tr, c = req.trace_clip](int clip, int64_t frame, const model::Pose& world, const float* contact) {
      if (clip != c || frame >= tr.frames) return;
      for (int j = 0; j < model::kNumSegments; ++j)
        for (int k = 0; k < 3; ++k) tr.pred[size_t((frame * model::kNumSegments + j) * 3 + k)] = float(world.pos[size_t(j)][k]);
      if (contact)
        for (int k = 0; k < 2; ++k) tr.pred_contact[size_t(frame * 2 + k)] = contact[k];
    };
  }
  OnlineResult res = evaluate_online(model, clips, oo);
  r.frames = res.frames;
  r.skipped = res.skipped;
  r.category_names = res.category_names;
  r.blend = res.blend.result();
  r.proj = res.proj.result();
  r.traj = res.traj.result();
  r.baseline = res.baseline.result();
  r.by_category = res.blend.by_category();
  r.by_segment = res.blend.by_segment();
  if (req.calib) {
    if (req.progress) oc.on_clip_done = [&](int d, int k) { req.progress("calibrated skeleton", d, k); };
    r.calibrated = evaluate_online(model, clips, oc).blend.result();
    r.has_calibrated = true;
  }
  return r;
}

namespace {

std::string row(const std::string& label, const Metrics& m, const std::vector<std::string>& cols) {
  char buf[32];
  std::string s;
  std::snprintf(buf, sizeof buf, "%-26s", label.c_str());
  s += buf;
  for (const auto& [n, v] : m.named()) {
    bool want = false;
    for (const auto& c : cols) want = want || c == n;
    if (!want) continue;
    std::snprintf(buf, sizeof buf, " %8s", format_metric(v).c_str());
    s += buf;
  }
  return s + "\n";
}

std::string header(const std::vector<std::string>& cols) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%-26s", "");
  std::string s = buf;
  for (const auto& c : cols) {
    std::snprintf(buf, sizeof buf, " %8s", c.c_str());
    s += buf;
  }
  return s + "\n";
}

}  // namespace

std::string format_report(const EvalReport& r) {
  std::ostringstream o;
  o << r.model_label << " evaluation: " << r.clips << " clips, " << r.frames << " frames (" << r.split
    << "), online protocol, " << (r.sample_z ? "z ~ N(0, I) seeded" : "z = 0")
    << (r.oracle_contacts ? ", ground-truth contacts condition the L-Model" : "")
    << (r.oracle_history ? ", ground-truth previous lower body (teacher forcing)"
                         : r.feedback ? "" : ", no lower-body feedback (zero history)")
    << "\n";
  auto list = [](const std::vector<std::string>& v) {
    std::string s;
    for (const std::string& x : v) s += (s.empty() ? "" : ", ") + x;
    return s;
  };
  if (!r.skipped.empty())
    o << "note: " << r.skipped.size() << " clips shorter than one window (30 frames) are not evaluated: "
      << list(r.skipped) << "\n";
  if (!r.partial_clips.empty())
    o << "note: " << r.partial_clips.size() << " partial-body clips (imported with --allow-partial; their missing "
      << "half is MVN's estimate, not ground truth): " << list(r.partial_clips) << "\n";
  o << "\n";
  const std::vector<std::string> t2 = {"MPPE",  "MPRE",  "MJPE",  "MJRE",  "ContAcc",
                                       "ContPrior", "MUJPE", "MUJRE", "MLJPE", "MLJRE"};
  o << "Table 2 layout (cm, deg, %):\n" << header(t2);
  o << row(r.model_label, r.blend, t2);
  if (r.has_calibrated) o << row(r.model_label + "* (calibrated)", r.calibrated, t2);
  if (r.baseline.frames) o << row("mean pose (baseline)", r.baseline, t2);
  if (r.has_calibrated) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "(calibrated skeletons: mean bone-length error %.2f cm)\n", r.calib_bone_error_cm);
    o << buf;
  }
  const std::vector<std::string> t5 = {"MPPE", "MJPE", "ContAcc", "ContPrior", "MPJVE", "Jitter"};
  o << "\nTable 5 layout: reference frames (cm, %, cm/s, 10^2 m/s^3; ContPrior: \"always in contact\"):\n"
    << header(t5);
  const bool both = r.proj.frames && r.traj.frames;
  if (both) o << row("R_proj stream", r.proj, t5) << row("R_traj stream", r.traj, t5);
  o << row(both ? std::string("R_proj,traj (blend)") : r.model_label, r.blend, t5);
  char jb[96];
  std::snprintf(jb, sizeof jb, "(ground-truth jitter %.2f)\n", r.blend.jitter_gt);
  o << jb;
  o << "\nPer motion category (blend):\n" << header({"frames", "MPPE", "MJPE", "MLJPE", "ContAcc", "ContPrior"});
  for (const auto& [c, m] : r.by_category) {
    char buf[192];
    std::snprintf(buf, sizeof buf, "%-26s %8ld %8.2f %8.2f %8.2f %8s %8s\n",
                  c < int(r.category_names.size()) ? r.category_names[size_t(c)].c_str() : "?", long(m.frames), m.mppe,
                  m.mjpe, m.mljpe, format_metric(m.contact_acc).c_str(), format_metric(m.contact_prior).c_str());
    o << buf;
  }
  o << "\nPer segment (blend): position cm / rotation deg\n";
  const auto& names = model::segment_names();
  for (size_t j = 0; j < r.by_segment.size(); ++j) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "  %-14s %7.2f %7.2f\n", std::string(names[j]).c_str(), r.by_segment[j].first,
                  r.by_segment[j].second);
    o << buf;
  }
  return o.str();
}

namespace {
std::string json_metrics(const Metrics& m) {
  std::ostringstream o;
  o.precision(6);
  o << "{\"frames\": " << m.frames;
  for (const auto& [n, v] : m.named()) {
    o << ", \"" << n << "\": ";
    if (std::isfinite(v))
      o << v;
    else
      o << "null";
  }
  return o.str() + "}";
}
std::string json_str(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    o += c;
  }
  return o + "\"";
}
}  // namespace

void write_report_json(const std::string& path, const EvalReport& r) {
  std::ofstream f(path);
  DIVA_CHECK(f.good(), path, ": cannot write the JSON report");
  f << "{\n  \"checkpoint\": " << json_str(r.checkpoint) << ",\n  \"data\": " << json_str(r.data_dir)
    << ",\n  \"split\": " << json_str(r.split) << ",\n  \"model\": " << json_str(r.model_label)
    << ",\n  \"oracle_contacts\": " << (r.oracle_contacts ? "true" : "false")
    << ",\n  \"feedback\": " << (r.feedback ? "true" : "false")
    << ",\n  \"oracle_history\": " << (r.oracle_history ? "true" : "false") << ",\n  \"clips\": " << r.clips << ",\n  \"frames\": " << r.frames
    << ",\n  \"units\": {\"position\": \"cm\", \"rotation\": \"deg\", \"contact\": \"%\", \"velocity\": \"cm/s\", "
       "\"jitter\": \"1e2 m/s^3\"},\n  \"blend\": " << json_metrics(r.blend)
    << ",\n  \"proj\": " << json_metrics(r.proj) << ",\n  \"traj\": " << json_metrics(r.traj)
    << ",\n  \"baseline_mean_pose\": " << json_metrics(r.baseline);
  if (r.has_calibrated)
    f << ",\n  \"calibrated\": " << json_metrics(r.calibrated) << ",\n  \"calib_bone_error_cm\": " << r.calib_bone_error_cm;
  for (const auto& [key, names] : {std::pair{"skipped_short_clips", &r.skipped}, {"partial_body_clips", &r.partial_clips}}) {
    f << ",\n  \"" << key << "\": [";
    for (size_t i = 0; i < names->size(); ++i) f << (i ? ", " : "") << json_str((*names)[i]);
    f << "]";
  }
  f << ",\n  \"by_category\": {";
  bool first = true;
  for (const auto& [c, m] : r.by_category) {
    f << (first ? "\n" : ",\n") << "    " << json_str(c < int(r.category_names.size()) ? r.category_names[size_t(c)] : "?")
      << ": " << json_metrics(m);
    first = false;
  }
  f << "\n  },\n  \"by_segment\": {";
  for (size_t j = 0; j < r.by_segment.size(); ++j)
    f << (j ? ",\n" : "\n") << "    " << json_str(std::string(model::segment_names()[j])) << ": {\"position_cm\": "
      << r.by_segment[j].first << ", \"rotation_deg\": " << r.by_segment[j].second << "}";
  f << "\n  }\n}\n";
}

void write_report_csv(const std::string& path, const EvalReport& r) {
  std::ofstream f(path);
  DIVA_CHECK(f.good(), path, ": cannot write the CSV report");
  f << "set,name,frames";
  for (const auto& [n, v] : Metrics{}.named()) f << "," << n;
  f << "\n";
  auto line = [&](const std::string& set, const std::string& name, const Metrics& m) {
    f << set << "," << name << "," << m.frames;
    for (const auto& [n, v] : m.named()) f << "," << v;
    f << "\n";
  };
  line("overall", "blend", r.blend);
  if (r.proj.frames) line("overall", "proj", r.proj);
  if (r.traj.frames) line("overall", "traj", r.traj);
  if (r.baseline.frames) line("overall", "baseline_mean_pose", r.baseline);
  if (r.has_calibrated) line("overall", "calibrated", r.calibrated);
  for (const auto& [c, m] : r.by_category)
    line("category", c < int(r.category_names.size()) ? r.category_names[size_t(c)] : "?", m);
}

}  // namespace diva::train
