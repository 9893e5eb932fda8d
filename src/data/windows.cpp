#include "data/windows.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "data/synth.h"
#include "nn/error.h"

namespace diva::data {

WindowDataset::WindowDataset(const std::vector<Clip>& clips, const WindowOptions& opt) : opt_(opt) {
  DIVA_CHECK(opt.stride >= 1, "WindowDataset: stride must be >= 1, got ", opt.stride);
  DIVA_CHECK(!clips.empty(), "WindowDataset: no clips");
  fps_ = clips.front().fps;
  for (const Clip& c : clips)
    DIVA_CHECK(std::abs(c.fps - fps_) < 1e-9, "WindowDataset: clip '", c.name, "' is at ", c.fps,
               " Hz, the first clip at ", fps_, " Hz; resample on import (divadata convert --fps)");
  tables_.resize(clips.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (size_t i = 0; i < clips.size(); ++i) tables_[i] = std::make_unique<FrameTable>(clips[i]);
  for (size_t i = 0; i < clips.size(); ++i) {
    const Clip& c = clips[i];
    subjects_.push_back(c.subject_id);
    std::vector<int32_t> map;
    for (const auto& n : c.category_names) {
      auto it = std::find(category_names_.begin(), category_names_.end(), n);
      if (it == category_names_.end()) {
        category_names_.push_back(n);
        it = category_names_.end() - 1;
      }
      map.push_back(int32_t(it - category_names_.begin()));
    }
    category_map_.push_back(map);
    for (int64_t s = 0; s + kRawWindow <= c.frames; s += opt.stride) windows_.push_back({int32_t(i), s});
  }
}

namespace {
void ensure(nn::Tensor& t, const nn::Shape& shape) {
  if (!t.defined() || t.shape() != shape || t.dtype() != nn::DType::F32) t = nn::Tensor::empty(shape);
}
}  // namespace

void WindowDataset::fill(const int64_t* idx, int64_t n, Batch& b, const NormStats* norm, uint64_t augment_seed,
                         int64_t first) const {
  DIVA_CHECK(n >= 1, "WindowDataset::fill: empty batch");
  std::vector<WindowRef> refs(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    DIVA_CHECK(idx[i] >= 0 && idx[i] < size(), "WindowDataset::fill: window ", idx[i], " outside [0, ", size(), ")");
    refs[size_t(i)] = windows_[size_t(idx[i])];
  }
  fill_refs(refs.data(), n, b, norm, augment_seed, first);
}

const FrameTable& WindowDataset::table(int clip) const {
  DIVA_CHECK(clip >= 0 && clip < num_clips(), "WindowDataset::table: clip ", clip, " outside [0, ", num_clips(), ")");
  return *tables_[size_t(clip)];
}

void WindowDataset::fill_refs(const WindowRef* refs, int64_t n, Batch& b, const NormStats* norm,
                              uint64_t augment_seed, int64_t first) const {
  DIVA_CHECK(n >= 1, "WindowDataset::fill_refs: empty batch");
  for (int64_t i = 0; i < n; ++i) {
    const WindowRef& w = refs[i];
    DIVA_CHECK(w.clip >= 0 && w.clip < num_clips(), "WindowDataset::fill_refs: clip ", w.clip, " outside [0, ",
               num_clips(), ")");
    DIVA_CHECK(w.start >= 0 && w.start + kRawWindow <= tables_[size_t(w.clip)]->frames(),
               "WindowDataset::fill_refs: window at ", w.start, " outside clip ", w.clip, "'s ",
               tables_[size_t(w.clip)]->frames(), " frames");
  }
  ensure(b.x_proj, {n, kWindow, kFeatureDim});
  ensure(b.x_traj, {n, kWindow, kFeatureDim});
  ensure(b.y_proj, {n, kWindow, kFullDim});
  ensure(b.y_traj, {n, kWindow, kFullDim});
  ensure(b.y_prev_lower_proj, {n, kWindow, kLowerDim});
  ensure(b.y_prev_lower_traj, {n, kWindow, kLowerDim});
  ensure(b.contacts, {n, kWindow, kContactDim});
  ensure(b.traj_to_proj, {n, 3, 3});
  ensure(b.x_world, {n, kWindow, kAvatarPoserDim});
  ensure(b.proj_to_world, {n, 3, 3});
  b.frames.resize(size_t(n));
  b.size = n;
  b.category.resize(size_t(n));
  b.clip.resize(size_t(n));
  b.start.resize(size_t(n));
  float* xp = b.x_proj.data<float>();
  float* xt = b.x_traj.data<float>();
  float* yp = b.y_proj.data<float>();
  float* yt = b.y_traj.data<float>();
  float* lp = b.y_prev_lower_proj.data<float>();
  float* lt = b.y_prev_lower_traj.data<float>();
  float* ct = b.contacts.data<float>();
  float* dd = b.traj_to_proj.data<float>();
  float* xw = b.x_world.data<float>();
  float* pw = b.proj_to_world.data<float>();
  const bool augment = augment_seed != 0 && opt_.augment.any();
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) {
    const WindowRef& w = refs[i];
    const FrameTable& clean = *tables_[size_t(w.clip)];
    // Augmented: the window's own copy with perturbed tracker slots (its targets are the
    // clean copies of the body's slots).
    std::unique_ptr<FrameTable> own;
    if (augment) {
      own = std::make_unique<FrameTable>(clean, w.start, kRawWindow);
      nn::Rng rng(augment_seed ^ (0x9E3779B97F4A7C15ull * uint64_t(first + i + 1)));
      perturb_trackers(clean, w.start, kRawWindow, opt_.augment, rng, *own, 0);
    }
    const FrameTable& ft = own ? *own : clean;
    const int64_t start = own ? 0 : w.start;
    const WindowFrames rf = reference_frames(ft, start, opt_.features);
    window_features(ft, start, rf.proj, xp + i * kWindow * kFeatureDim, opt_.features);
    window_features(ft, start, rf.traj, xt + i * kWindow * kFeatureDim, opt_.features);
    window_targets(ft, start, rf.proj, yp + i * kWindow * kFullDim, lp + i * kWindow * kLowerDim);
    window_targets(ft, start, rf.traj, yt + i * kWindow * kFullDim, lt + i * kWindow * kLowerDim);
    window_contacts(ft, start, ct + i * kWindow * kContactDim);
    const Mat3 D = traj_to_proj(rf);
    const Mat3 P = rf.proj.rotation();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        dd[i * 9 + r * 3 + c] = float(D(r, c));
        pw[i * 9 + r * 3 + c] = float(P(r, c));
      }
    avatarposer_features(ft, start, xw + i * kWindow * kAvatarPoserDim);
    b.frames[size_t(i)] = rf;
    b.category[size_t(i)] = category_map_[size_t(w.clip)][size_t(ft.category(start + kWindow))];
    b.clip[size_t(i)] = w.clip;
    b.start[size_t(i)] = w.start;
  }
  if (norm && !norm->empty()) norm->apply(b);
}

NormSums::NormSums() {
  for (int f = 0; f < 2; ++f) sum[f].assign(kFeatureDim, 0.0), sumsq[f].assign(kFeatureDim, 0.0);
}

void NormSums::add(const NormSums& o) {
  frames += o.frames;
  for (int f = 0; f < 2; ++f)
    for (int c = 0; c < kFeatureDim; ++c) sum[f][size_t(c)] += o.sum[f][size_t(c)], sumsq[f][size_t(c)] += o.sumsq[f][size_t(c)];
}

void NormSums::to_row(double* row) const {
  *row++ = frames;
  for (int f = 0; f < 2; ++f) row = std::copy(sum[f].begin(), sum[f].end(), row);
  for (int f = 0; f < 2; ++f) row = std::copy(sumsq[f].begin(), sumsq[f].end(), row);
}

NormSums NormSums::from_row(const double* row) {
  NormSums s;
  s.frames = *row++;
  for (int f = 0; f < 2; ++f, row += kFeatureDim) std::copy_n(row, kFeatureDim, s.sum[f].begin());
  for (int f = 0; f < 2; ++f, row += kFeatureDim) std::copy_n(row, kFeatureDim, s.sumsq[f].begin());
  return s;
}

NormStats NormSums::stats() const {
  DIVA_CHECK(frames > 0, "NormSums::stats: no frame was counted");
  NormStats st;
  std::vector<float>* means[2] = {&st.mean_proj, &st.mean_traj};
  std::vector<float>* stds[2] = {&st.std_proj, &st.std_traj};
  for (int f = 0; f < 2; ++f) {
    means[f]->resize(kFeatureDim);
    stds[f]->resize(kFeatureDim);
    for (int c = 0; c < kFeatureDim; ++c) {
      const double m = sum[f][size_t(c)] / frames, var = std::max(sumsq[f][size_t(c)] / frames - m * m, 0.0);
      const double sd = std::sqrt(var);
      (*means[f])[size_t(c)] = float(m);
      (*stds[f])[size_t(c)] = sd < 1e-4 ? 1.0f : float(sd);
    }
  }
  return st;
}

NormStats WindowDataset::compute_stats(int64_t max_windows, uint64_t seed) const {
  return stat_sums(max_windows, seed).stats();
}

NormSums WindowDataset::stat_sums(int64_t max_windows, uint64_t seed) const {
  DIVA_CHECK(size() > 0, "compute_stats: the dataset has no window");
  std::vector<int64_t> idx(static_cast<size_t>(size()));
  for (int64_t i = 0; i < size(); ++i) idx[size_t(i)] = i;
  nn::Rng rng(seed);
  for (int64_t i = size() - 1; i > 0; --i) std::swap(idx[size_t(i)], idx[size_t(rng.randint(i + 1))]);
  const int64_t n = std::min<int64_t>(max_windows, size());
  // Accumulate in double over chunks so the batch memory stays small.
  NormSums s;
  Batch b;
  for (int64_t at = 0; at < n; at += 1024) {
    const int64_t m = std::min<int64_t>(1024, n - at);
    fill(idx.data() + at, m, b);
    for (int f = 0; f < 2; ++f) {
      const float* x = (f == 0 ? b.x_proj : b.x_traj).data<float>();
      for (int64_t r = 0; r < m * kWindow; ++r)
        for (int c = 0; c < kFeatureDim; ++c) {
          const double v = x[r * kFeatureDim + c];
          s.sum[f][size_t(c)] += v, s.sumsq[f][size_t(c)] += v * v;
        }
    }
  }
  s.frames = double(n) * kWindow;
  return s;
}

void NormStats::apply(Batch& b) const {
  DIVA_CHECK(mean_proj.size() == size_t(kFeatureDim) && std_proj.size() == size_t(kFeatureDim) &&
                 mean_traj.size() == size_t(kFeatureDim) && std_traj.size() == size_t(kFeatureDim),
             "NormStats::apply: statistics must have ", kFeatureDim, " channels per frame");
  for (int f = 0; f < 2; ++f) {
    float* x = (f == 0 ? b.x_proj : b.x_traj).data<float>();
    const float* m = (f == 0 ? mean_proj : mean_traj).data();
    const float* sd = (f == 0 ? std_proj : std_traj).data();
    float inv[kFeatureDim];
    for (int c = 0; c < kFeatureDim; ++c) inv[c] = 1.0f / sd[c];
    const int64_t rows = b.size * kWindow;
#pragma omp parallel for schedule(static)
    for (int64_t r = 0; r < rows; ++r)
      for (int c = 0; c < kFeatureDim; ++c) x[r * kFeatureDim + c] = (x[r * kFeatureDim + c] - m[c]) * inv[c];
  }
}

void NormStats::save(h5::File& f, const std::string& group) const {
  DIVA_CHECK(!empty(), "NormStats::save: no statistics");
  f.write(group + "/mean_proj", mean_proj.data(), {kFeatureDim});
  f.write(group + "/std_proj", std_proj.data(), {kFeatureDim});
  f.write(group + "/mean_traj", mean_traj.data(), {kFeatureDim});
  f.write(group + "/std_traj", std_traj.data(), {kFeatureDim});
}

NormStats NormStats::load(const h5::File& f, const std::string& group) {
  NormStats s;
  s.mean_proj = f.read<float>(group + "/mean_proj", {kFeatureDim});
  s.std_proj = f.read<float>(group + "/std_proj", {kFeatureDim});
  s.mean_traj = f.read<float>(group + "/mean_traj", {kFeatureDim});
  s.std_traj = f.read<float>(group + "/std_traj", {kFeatureDim});
  for (const auto* v : {&s.std_proj, &s.std_traj})
    for (float x : *v)
      DIVA_CHECK(std::isfinite(x) && x > 0, f.path(), ": ", group, ": a normalisation std is ", x,
                 ", expected positive");
  return s;
}

EpochSampler::EpochSampler(int64_t n, int64_t batch_size, uint64_t seed, bool shuffle, bool drop_last)
    : n_(n), batch_(batch_size), seed_(seed), shuffle_(shuffle), drop_last_(drop_last) {
  DIVA_CHECK(batch_size >= 1, "EpochSampler: batch size must be >= 1, got ", batch_size);
  DIVA_CHECK(n >= (drop_last ? batch_size : 1), "EpochSampler: ", n, " items, fewer than one batch of ", batch_size);
  new_epoch();
}

int64_t EpochSampler::batches_per_epoch() const { return drop_last_ ? n_ / batch_ : (n_ + batch_ - 1) / batch_; }

void EpochSampler::new_epoch() {
  ++epoch_;
  pos_ = 0;
  order_.resize(size_t(n_));
  for (int64_t i = 0; i < n_; ++i) order_[size_t(i)] = i;
  if (shuffle_) {
    nn::Rng rng(seed_ ^ (0x9E3779B97F4A7C15ull * uint64_t(epoch_ + 1)));
    for (int64_t i = n_ - 1; i > 0; --i) std::swap(order_[size_t(i)], order_[size_t(rng.randint(i + 1))]);
  }
}

EpochSampler::Draw EpochSampler::next() {
  const int64_t left = n_ - pos_;
  if (left <= 0 || (drop_last_ && left < batch_)) new_epoch();
  const Draw d{order_.data() + pos_, std::min(batch_, n_ - pos_)};
  pos_ += d.count;
  ++batches_;
  return d;
}

void EpochSampler::skip(int64_t n) {
  for (int64_t k = 0; k < n; ++k) (void)next();
}

BatchSampler::BatchSampler(const WindowDataset& ds, int64_t batch_size, uint64_t seed, bool shuffle, bool drop_last)
    : ds_(ds), seed_(seed), order_([&] {
        DIVA_CHECK(batch_size >= 1, "BatchSampler: batch size must be >= 1, got ", batch_size);
        DIVA_CHECK(ds.size() >= (drop_last ? batch_size : 1), "BatchSampler: dataset has ", ds.size(),
                   " windows, fewer than one batch of ", batch_size);
        return EpochSampler(ds.size(), batch_size, seed, shuffle, drop_last);
      }()) {}

BatchSampler::BatchDraw BatchSampler::draw() {
  // A per-batch augmentation seed from the sampler's seed and the batch count, so a
  // resumed run (skip) perturbs exactly as an uninterrupted one.
  BatchDraw out;
  if (ds_.options().augment.any())
    out.augment_seed = std::max<uint64_t>(1, (seed_ * 0xD1B54A32D192ED03ull) ^ uint64_t(order_.batches() + 1));
  const EpochSampler::Draw d = order_.next();
  out.indices.assign(d.indices, d.indices + d.count);
  return out;
}

void BatchSampler::fill(const BatchDraw& d, int64_t first, int64_t n, Batch& b, const NormStats* norm) const {
  DIVA_CHECK(first >= 0 && n >= 1 && first + n <= int64_t(d.indices.size()), "BatchSampler::fill: windows [", first,
             ", ", first + n, ") of a batch of ", d.indices.size());
  ds_.fill(d.indices.data() + first, n, b, norm, d.augment_seed, first);
}

void BatchSampler::next(Batch& b, const NormStats* norm) {
  const BatchDraw d = draw();
  fill(d, 0, int64_t(d.indices.size()), b, norm);
}

std::vector<ManifestEntry> split_entries(const std::string& dir, const std::string& split) {
  std::vector<ManifestEntry> out;
  for (ManifestEntry& e : read_manifest((std::filesystem::path(dir) / "manifest.tsv").string()))
    if (e.split == split) out.push_back(std::move(e));
  DIVA_CHECK(!out.empty(), "load_split: ", dir, "/manifest.tsv lists no clip in split '", split, "'");
  return out;
}

std::vector<Clip> load_clips(const std::string& dir, const std::vector<ManifestEntry>& entries) {
  std::vector<Clip> clips(entries.size());
  for (size_t i = 0; i < entries.size(); ++i)  // HDF5: one thread
    clips[i] = read_clip((std::filesystem::path(dir) / entries[i].file).string());
  return clips;
}

std::vector<Clip> load_split(const std::string& dir, const std::string& split) {
  return load_clips(dir, split_entries(dir, split));
}

int64_t windows_in(int64_t frames, int stride) {
  DIVA_CHECK(stride >= 1, "windows_in: stride must be >= 1, got ", stride);
  return frames < kRawWindow ? 0 : (frames - kRawWindow) / stride + 1;
}

std::vector<int> deal_clips(const std::vector<ManifestEntry>& entries, int shares, int stride) {
  DIVA_CHECK(shares >= 1, "deal_clips: shares must be >= 1, got ", shares);
  std::vector<size_t> order(entries.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return windows_in(entries[a].frames, stride) > windows_in(entries[b].frames, stride);
  });
  std::vector<int64_t> windows(size_t(shares), 0), clips(size_t(shares), 0);
  std::vector<int> share(entries.size(), 0);
  for (size_t i : order) {
    int best = 0;
    for (int k = 1; k < shares; ++k)
      if (std::pair(windows[size_t(k)], clips[size_t(k)]) < std::pair(windows[size_t(best)], clips[size_t(best)]))
        best = k;
    share[i] = best;
    windows[size_t(best)] += windows_in(entries[i].frames, stride);
    ++clips[size_t(best)];
  }
  return share;
}

CalibrationBatch calibration_batch(const std::vector<const Clip*>& clips) {
  DIVA_CHECK(!clips.empty(), "calibration_batch: no clips");
  const int64_t B = int64_t(clips.size());
  CalibrationBatch cb;
  cb.x = nn::Tensor::empty({B, kNumCalibrationPoses, 3, 9});
  cb.y = nn::Tensor::empty({B, kCalibJoints, 3});
  for (int64_t i = 0; i < B; ++i)
    calibration_sample(*clips[size_t(i)], cb.x.data<float>() + i * kNumCalibrationPoses * 27,
                       cb.y.data<float>() + i * kCalibJoints * 3);
  return cb;
}

}  // namespace diva::data
