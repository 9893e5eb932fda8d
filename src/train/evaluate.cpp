#include "train/evaluate.h"

#include <algorithm>
#include <map>
#include <memory>

#include "data/online.h"
#include "nn/tape.h"

namespace diva::train {

using data::kFeatureDim;
using data::kFullDim;
using data::kLowerDim;
using data::kUpperDim;
using data::kWindow;
using model::Vec3;
using nn::Tensor;

namespace {

// Per-clip state of the slide.
struct Track {
  const data::Clip* clip;
  std::unique_ptr<data::FrameTable> table;
  int64_t windows = 0;  // predicted frames
  model::Offsets skeleton;
  std::vector<int> category_map;  // clip-local -> global
  data::LowerFeedback prev;  // the previous window's predicted lower body
  bool has_prev = false;
};

// Window a's last frame of a P-Model's output (B, T, ...): its full body (207).
void last_frame_full(const model::PModelOut& p, int64_t a, float* full) {
  const float* upper = p.upper.data<float>() + a * kWindow * kUpperDim;
  const float* lower = p.lower.data<float>() + a * kWindow * kLowerDim;
  std::copy(upper + (kWindow - 1) * kUpperDim, upper + kWindow * kUpperDim, full);
  std::copy(lower + (kWindow - 1) * kLowerDim, lower + kWindow * kLowerDim, full + kUpperDim);
}

}  // namespace

OnlineResult evaluate_online(model::FModel& model, const std::vector<const data::Clip*>& clips,
                             const OnlineOptions& opt) {
  DIVA_CHECK(opt.skeletons.empty() || opt.skeletons.size() == clips.size(), "evaluate_online: ",
             opt.skeletons.size(), " skeletons for ", clips.size(), " clips");
  DIVA_CHECK(model.options.frames == kWindow, "evaluate_online: the model's window is ", model.options.frames,
             " frames; the data layer provides ", kWindow);
  OnlineResult res;
  std::map<std::string, int> cat_index;
  std::vector<Track> tracks;
  double fps = 0;
  std::string short_clips;
  for (size_t c = 0; c < clips.size(); ++c) {
    DIVA_CHECK(opt.model_fps <= 0 || std::abs(clips[c]->fps - opt.model_fps) < 1e-6 * opt.model_fps, "clip '",
               clips[c]->name, "' is at ", clips[c]->fps, " Hz, the model was trained at ", opt.model_fps,
               " Hz: resample it (divaeval --resample, or divadata convert --fps ", opt.model_fps, ")");
    if (clips[c]->frames < data::kRawWindow) {
      res.skipped.push_back(clips[c]->name);
      short_clips += (short_clips.empty() ? "" : ", ") + clips[c]->name + " (" + std::to_string(clips[c]->frames) +
                     " frames)";
    }
    Track tr;
    tr.clip = clips[c];
    tr.table = std::make_unique<data::FrameTable>(*clips[c]);
    if (opt.perturb.any()) {
      nn::Rng prng(opt.perturb_seed + 0x9E3779B97F4A7C15ull * uint64_t(c));
      data::perturb_trackers(*tr.table, 0, tr.table->frames(), opt.perturb, prng, *tr.table, 0);
    }
    tr.windows = std::max<int64_t>(0, clips[c]->frames - data::kRawWindow + 1);
    if (opt.max_frames >= 0) tr.windows = std::min(tr.windows, opt.max_frames);
    tr.skeleton = opt.skeletons.empty() ? clips[c]->offsets : opt.skeletons[c];
    for (const std::string& n : clips[c]->category_names) {
      auto it = cat_index.find(n);
      if (it == cat_index.end()) {
        it = cat_index.emplace(n, int(res.category_names.size())).first;
        res.category_names.push_back(n);
      }
      tr.category_map.push_back(it->second);
    }
    DIVA_CHECK(fps == 0 || std::abs(fps - clips[c]->fps) < 1e-9, "evaluate_online: clips have different frame rates (",
               fps, " and ", clips[c]->fps, " Hz)");
    fps = clips[c]->fps;
    tracks.push_back(std::move(tr));
  }
  for (MetricAccumulator* a : {&res.blend, &res.proj, &res.traj, &res.baseline}) {
    *a = MetricAccumulator(fps > 0 ? fps : 60.0);
  }
  int64_t longest = 0;
  for (const Track& t : tracks) longest = std::max(longest, t.windows);
  DIVA_CHECK(clips.empty() || longest > 0 || opt.max_frames == 0, "evaluate_online: no clip is long enough for one window of ",
             data::kRawWindow, " frames, nothing to evaluate: ", short_clips);

  nn::NoGrad no_grad;
  model.eval();
  nn::Rng zrng(opt.seed);
  const int64_t T = kWindow;
  const bool has_proj = bool(model.proj), has_traj = bool(model.traj);  // the baselines have neither
  const bool world_input = model.options.arch == model::Arch::AvatarPoser;
  std::vector<float> gt_proj(size_t(T * kFullDim)), contacts(size_t(T * 2));
  data::WindowInputs win;
  int done = 0;
  for (int64_t s = 0; s < longest; ++s) {
    std::vector<int> active;
    for (int c = 0; c < int(tracks.size()); ++c)
      if (s < tracks[size_t(c)].windows) active.push_back(c);
    const int64_t A = int64_t(active.size());
    win.resize(A, world_input);
    Tensor gc = opt.oracle_contacts ? Tensor::empty({A, T, 2}) : Tensor();
    for (int64_t a = 0; a < A; ++a) {
      Track& tr = tracks[size_t(active[size_t(a)])];
      win.set(a, *tr.table, s, opt.features, tr.has_prev && opt.feedback && !opt.oracle_history ? &tr.prev : nullptr);
      if (gc.defined()) data::window_contacts(*tr.table, s, gc.data<float>() + a * T * 2);
      if (opt.oracle_history) {  // the ground truth in place of the feedback
        const data::WindowFrames& wf = win.frames[size_t(a)];
        data::window_targets(*tr.table, s, wf.proj, nullptr, win.prev_lower_proj.data<float>() + a * T * kLowerDim);
        data::window_targets(*tr.table, s, wf.traj, nullptr, win.prev_lower_traj.data<float>() + a * T * kLowerDim);
      }
    }
    model::FModelInputs in = win.model_inputs(opt.use_contacts, opt.sample_z ? &zrng : nullptr, model.options.latent);
    in.proj.oracle_contacts = in.traj.oracle_contacts = opt.oracle_contacts;
    in.proj.gt_contact = in.traj.gt_contact = gc;
    // The newest frame of each window: the B-Model's decoders run for it alone.
    const model::FModelOut out = model.forward_last_frame(in);

    for (int64_t a = 0; a < A; ++a) {
      Track& tr = tracks[size_t(active[size_t(a)])];
      const data::WindowFrames& wf = win.frames[size_t(a)];
      data::window_targets(*tr.table, s, wf.proj, gt_proj.data(), nullptr);
      if (!gc.defined()) data::window_contacts(*tr.table, s, contacts.data());
      const float* cg = (gc.defined() ? gc.data<float>() + a * T * 2 : contacts.data()) + (T - 1) * 2;
      const int local_cat = tr.table->category(s + T);
      const int cat = local_cat >= 0 && local_cat < int(tr.category_map.size()) ? tr.category_map[size_t(local_cat)] : -1;
      // Metrics compare world-space poses: position and rotation errors are the same in any
      // frame, but velocities and jitter must not difference across the per-window frames.
      const model::Pose gt = data::pose_to_world(model::pose_from_vector(gt_proj.data() + (T - 1) * kFullDim), wf.proj);
      const int seq = active[size_t(a)];

      const float* full = out.full.data<float>() + a * kFullDim;
      const float* cb = out.contact.defined() ? out.contact.data<float>() + a * 2 : nullptr;
      const model::Pose pb = win.world_pose(a, full, tr.skeleton);
      res.blend.add(pb, gt, cb, cg, cat, seq);
      if (opt.on_frame) opt.on_frame(active[size_t(a)], s + T, pb, cb);
      ++res.frames;
      if (!opt.mean_pose.empty()) res.baseline.add(win.world_pose(a, opt.mean_pose.data(), tr.skeleton), gt, nullptr, cg, cat, seq);
      if (s + 1 == tr.windows) {
        ++done;
        if (opt.on_clip_done) opt.on_clip_done(done, int(tracks.size()));
      }
      if (!has_proj && !has_traj) continue;
      float fp[kFullDim], ft[kFullDim];
      if (has_proj) {
        last_frame_full(out.proj, a, fp);
        res.proj.add(win.world_pose(a, fp, tr.skeleton), gt, out.proj.contact.data<float>() + (a * T + T - 1) * 2, cg, cat,
                     seq);
      }
      if (has_traj) {
        last_frame_full(out.traj, a, ft);
        res.traj.add(win.world_pose(a, ft, tr.skeleton, true), gt, out.traj.contact.data<float>() + (a * T + T - 1) * 2,
                     cg, cat, seq);
      }
      tr.prev.keep(has_proj ? out.proj.lower.data<float>() + a * T * kLowerDim : nullptr,
                   has_traj ? out.traj.lower.data<float>() + a * T * kLowerDim : nullptr, wf);
      tr.has_prev = true;
    }
  }
  return res;
}

std::vector<double> last_frame_pose_sums(const std::vector<data::Clip>& clips, int64_t max_windows, uint64_t seed) {
  std::vector<double> acc(static_cast<size_t>(kFullDim + 1), 0.0);
  std::vector<float> y(static_cast<size_t>(kWindow * kFullDim));
  nn::Rng rng(seed);
  std::vector<std::pair<int, int64_t>> refs;
  for (int c = 0; c < int(clips.size()); ++c)
    for (int64_t s = 0; s + data::kRawWindow <= clips[size_t(c)].frames; ++s) refs.emplace_back(c, s);
  DIVA_CHECK(!refs.empty(), "mean_last_frame_pose: no clip is long enough for a window");
  std::vector<std::unique_ptr<data::FrameTable>> tables(clips.size());
  const int64_t take = std::min<int64_t>(max_windows, int64_t(refs.size()));
  for (int64_t i = 0; i < take; ++i) {
    const auto& [c, s] = refs[size_t(take == int64_t(refs.size()) ? i : rng.randint(int64_t(refs.size())))];
    if (!tables[size_t(c)]) tables[size_t(c)] = std::make_unique<data::FrameTable>(clips[size_t(c)]);
    const data::WindowFrames wf = data::reference_frames(*tables[size_t(c)], s);
    data::window_targets(*tables[size_t(c)], s, wf.proj, y.data(), nullptr);
    for (int k = 0; k < kFullDim; ++k) acc[size_t(k)] += y[size_t((kWindow - 1) * kFullDim + k)];
  }
  acc[size_t(kFullDim)] = double(take);
  return acc;
}

std::vector<float> mean_pose_of(const std::vector<double>& sums) {
  DIVA_CHECK(sums.size() == size_t(kFullDim + 1) && sums.back() > 0, "mean_pose_of: expected ", kFullDim,
             " sums and a positive count");
  std::vector<float> mean(static_cast<size_t>(kFullDim));
  for (int k = 0; k < kFullDim; ++k) mean[size_t(k)] = float(sums[size_t(k)] / sums.back());
  return mean;
}

std::vector<float> mean_last_frame_pose(const std::vector<data::Clip>& clips, int64_t max_windows, uint64_t seed) {
  return mean_pose_of(last_frame_pose_sums(clips, max_windows, seed));
}

}  // namespace diva::train
