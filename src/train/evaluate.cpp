#include "train/evaluate.h"

#include <algorithm>
#include <map>
#include <memory>

#include "nn/ops/shape.h"
#include "nn/tape.h"

namespace diva::train {

using data::kFeatureDim;
using data::kFullDim;
using data::kLowerDim;
using data::kUpperDim;
using data::kWindow;
using model::Vec3;
using nn::Tensor;

void reexpress_lower(const float* src, const data::RefFrame& from, const data::RefFrame& to, float* dst, int T) {
  const model::Mat3 Rf = from.rotation();
  for (int t = 0; t < T; ++t)
    for (int j = 0; j < model::kNumLower; ++j) {
      const float* s = src + (t * model::kNumLower + j) * 9;
      float* d = dst + (t * model::kNumLower + j) * 9;
      const Vec3 p = to.to_local(Rf * Vec3(s[0], s[1], s[2]) + from.origin);
      for (int k = 0; k < 3; ++k) d[k] = float(p[k]);
      for (int c = 0; c < 2; ++c) {
        const Vec3 v = to.dir_to_local(Rf * Vec3(s[3 + 3 * c], s[4 + 3 * c], s[5 + 3 * c]));
        for (int k = 0; k < 3; ++k) d[3 + 3 * c + k] = float(v[k]);
      }
    }
}

namespace {

// Per-clip state of the slide.
struct Track {
  const data::Clip* clip;
  std::unique_ptr<data::FrameTable> table;
  int64_t windows = 0;  // predicted frames
  model::Offsets skeleton;
  std::vector<int> category_map;  // clip-local -> global
  std::vector<float> prev_proj, prev_traj;  // (T, 72) previous window's predicted lower body
  data::WindowFrames prev_frames;
  bool has_prev = false;
};

void last_frame_full(const float* upper, const float* lower, float* full) {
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
    tr.prev_proj.assign(size_t(kWindow * kLowerDim), 0.f);
    tr.prev_traj.assign(size_t(kWindow * kLowerDim), 0.f);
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
  const int64_t T = kWindow, latent = model.options.latent;
  const bool has_proj = bool(model.proj), has_traj = bool(model.traj);  // the baselines have neither
  const bool world_input = model.options.arch == model::Arch::AvatarPoser;
  std::vector<float> gt_proj(size_t(T * kFullDim)), contacts(size_t(T * 2));
  int done = 0;
  for (int64_t s = 0; s < longest; ++s) {
    std::vector<int> active;
    for (int c = 0; c < int(tracks.size()); ++c)
      if (s < tracks[size_t(c)].windows) active.push_back(c);
    const int64_t A = int64_t(active.size());
    Tensor xp = Tensor::empty({A, T, kFeatureDim}), xt = Tensor::empty({A, T, kFeatureDim});
    Tensor lp = Tensor::empty({A, T, kLowerDim}), lt = Tensor::empty({A, T, kLowerDim});
    Tensor D = Tensor::empty({A, 3, 3});
    Tensor xw = world_input ? Tensor::empty({A, T, data::kAvatarPoserDim}) : Tensor();
    Tensor P = world_input ? Tensor::empty({A, 3, 3}) : Tensor();
    Tensor gc = opt.oracle_contacts ? Tensor::empty({A, T, 2}) : Tensor();
    std::vector<data::WindowFrames> frames(static_cast<size_t>(A));
    for (int64_t a = 0; a < A; ++a) {
      Track& tr = tracks[size_t(active[size_t(a)])];
      frames[size_t(a)] = data::reference_frames(*tr.table, s, opt.features);
      const data::WindowFrames& wf = frames[size_t(a)];
      data::window_features(*tr.table, s, wf.proj, xp.data<float>() + a * T * kFeatureDim, opt.features);
      data::window_features(*tr.table, s, wf.traj, xt.data<float>() + a * T * kFeatureDim, opt.features);
      if (gc.defined()) data::window_contacts(*tr.table, s, gc.data<float>() + a * T * 2);
      float* pp = lp.data<float>() + a * T * kLowerDim;
      float* pt = lt.data<float>() + a * T * kLowerDim;
      if (opt.oracle_history) {
        data::window_targets(*tr.table, s, wf.proj, nullptr, pp);
        data::window_targets(*tr.table, s, wf.traj, nullptr, pt);
      } else if (tr.has_prev && opt.feedback) {
        reexpress_lower(tr.prev_proj.data(), tr.prev_frames.proj, wf.proj, pp, int(T));
        reexpress_lower(tr.prev_traj.data(), tr.prev_frames.traj, wf.traj, pt, int(T));
      } else {  // no history at the start: as if all of it were dropped (§3.5)
        std::fill(pp, pp + T * kLowerDim, 0.f);
        std::fill(pt, pt + T * kLowerDim, 0.f);
      }
      const model::Mat3 M = data::traj_to_proj(wf);
      for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k) D.data<float>()[a * 9 + r * 3 + k] = float(M(r, k));
      if (world_input) {
        data::avatarposer_features(*tr.table, s, xw.data<float>() + a * T * data::kAvatarPoserDim);
        const model::Mat3 R = wf.proj.rotation();
        for (int r = 0; r < 3; ++r)
          for (int k = 0; k < 3; ++k) P.data<float>()[a * 9 + r * 3 + k] = float(R(r, k));
      }
    }
    model::FModelInputs in;
    in.proj.x = xp;
    in.traj.x = xt;
    in.proj.prev_lower = lp;
    in.traj.prev_lower = lt;
    in.proj.use_contacts = in.traj.use_contacts = opt.use_contacts;
    in.proj.oracle_contacts = in.traj.oracle_contacts = opt.oracle_contacts;
    in.proj.gt_contact = in.traj.gt_contact = gc;
    in.proj.zero_z = in.traj.zero_z = !opt.sample_z;
    if (opt.sample_z) {
      in.proj.noise.eps = nn::randn({A, latent}, zrng);
      in.traj.noise.eps = nn::randn({A, latent}, zrng);
    }
    in.traj_to_proj = D;
    in.x_world = xw;
    in.proj_to_world = P;
    model::FModelOut out = model.forward(in, nullptr);
    const int64_t To = out.full.size(1);  // T, or 1 for AvatarPoser (its last frame)

    for (int64_t a = 0; a < A; ++a) {
      Track& tr = tracks[size_t(active[size_t(a)])];
      const data::WindowFrames& wf = frames[size_t(a)];
      data::window_targets(*tr.table, s, wf.proj, gt_proj.data(), nullptr);
      if (!gc.defined()) data::window_contacts(*tr.table, s, contacts.data());
      const float* last_x_proj = xp.data<float>() + (a * T + T - 1) * kFeatureDim;
      const float* last_x_traj = xt.data<float>() + (a * T + T - 1) * kFeatureDim;
      const Vec3 head_proj(last_x_proj[0], last_x_proj[1], last_x_proj[2]);
      const Vec3 head_traj(last_x_traj[0], last_x_traj[1], last_x_traj[2]);
      const float* cg = (gc.defined() ? gc.data<float>() + a * T * 2 : contacts.data()) + (T - 1) * 2;
      const int local_cat = tr.table->category(s + T);
      const int cat = local_cat >= 0 && local_cat < int(tr.category_map.size()) ? tr.category_map[size_t(local_cat)] : -1;
      // Metrics compare world-space poses: position and rotation errors are the same in any
      // frame, but velocities and jitter must not difference across the per-window frames.
      auto world = [](const model::Pose& p, const data::RefFrame& f) {
        model::Pose w = p;
        const model::Mat3 R = f.rotation();
        for (int j = 0; j < model::kNumSegments; ++j) {
          w.pos[size_t(j)] = R * p.pos[size_t(j)] + f.origin;
          w.rot[size_t(j)] = R * p.rot[size_t(j)];
        }
        return w;
      };
      const model::Pose gt = world(model::pose_from_vector(gt_proj.data() + (T - 1) * kFullDim), wf.proj);
      const int seq = active[size_t(a)];

      const float* full = out.full.data<float>() + (a * To + To - 1) * kFullDim;
      const float* cb = out.contact.defined() ? out.contact.data<float>() + (a * To + To - 1) * 2 : nullptr;
      const model::Pose pb = world(model::reconstruct_pose(full, head_proj, tr.skeleton), wf.proj);
      res.blend.add(pb, gt, cb, cg, cat, seq);
      if (opt.on_frame) opt.on_frame(active[size_t(a)], s + T, pb, cb);
      ++res.frames;
      if (!opt.mean_pose.empty())
        res.baseline.add(world(model::reconstruct_pose(opt.mean_pose.data(), head_proj, tr.skeleton), wf.proj), gt,
                         nullptr, cg, cat, seq);
      if (s + 1 == tr.windows) {
        ++done;
        if (opt.on_clip_done) opt.on_clip_done(done, int(tracks.size()));
      }
      if (!has_proj && !has_traj) continue;
      float fp[kFullDim], ft[kFullDim];
      if (has_proj) {
        last_frame_full(out.proj.upper.data<float>() + a * T * kUpperDim, out.proj.lower.data<float>() + a * T * kLowerDim, fp);
        res.proj.add(world(model::reconstruct_pose(fp, head_proj, tr.skeleton), wf.proj), gt,
                     out.proj.contact.data<float>() + (a * T + T - 1) * 2, cg, cat, seq);
        std::copy(out.proj.lower.data<float>() + a * T * kLowerDim, out.proj.lower.data<float>() + (a + 1) * T * kLowerDim,
                  tr.prev_proj.begin());
      }
      if (has_traj) {
        last_frame_full(out.traj.upper.data<float>() + a * T * kUpperDim, out.traj.lower.data<float>() + a * T * kLowerDim, ft);
        res.traj.add(world(model::reconstruct_pose(ft, head_traj, tr.skeleton), wf.traj), gt,
                     out.traj.contact.data<float>() + (a * T + T - 1) * 2, cg, cat, seq);
        std::copy(out.traj.lower.data<float>() + a * T * kLowerDim, out.traj.lower.data<float>() + (a + 1) * T * kLowerDim,
                  tr.prev_traj.begin());
      }
      tr.prev_frames = wf;
      tr.has_prev = true;
    }
  }
  return res;
}

std::vector<float> mean_last_frame_pose(const std::vector<data::Clip>& clips, int64_t max_windows, uint64_t seed) {
  std::vector<double> acc(static_cast<size_t>(kFullDim), 0.0);
  std::vector<float> y(static_cast<size_t>(kWindow * kFullDim));
  nn::Rng rng(seed);
  int64_t n = 0;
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
    ++n;
  }
  std::vector<float> mean(static_cast<size_t>(kFullDim));
  for (int k = 0; k < kFullDim; ++k) mean[size_t(k)] = float(acc[size_t(k)] / double(n));
  return mean;
}

}  // namespace diva::train
