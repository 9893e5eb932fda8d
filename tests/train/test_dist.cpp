// The single-process parts of data-parallel training (issue 16): the fixed summation
// tree, the chunk shares, BatchNorm over chunks, and a chunked run's determinism and
// resume. The multi-rank checks (bitwise equality for 1, 2 and 4 ranks, resume across
// rank counts, a signal to one rank, a killed rank) run under mpirun:
// scripts/mpi_check.sh, ctest mpi_*.
#include <catch2/catch.hpp>

#include <filesystem>
#include <set>

#include "nn/layers.h"
#include "nn/ops/norm.h"
#include "nn/ops/shape.h"
#include "support/helpers.h"
#include "data/synth.h"
#include "train/data_source.h"
#include "train/dist.h"
#include "train/train_step.h"
#include "train/trainer.h"
#include "train_helpers.h"

using diva::test::ci_config;
using diva::test::error_of;
using diva::test::quiet;
using diva::test::tmp_dir;

using namespace diva;
using namespace diva::train;

namespace {

std::vector<float> random_vector(int64_t n, nn::Rng& rng) {
  std::vector<float> v(static_cast<size_t>(n));
  for (float& x : v) x = float(rng.normal() * std::pow(10.0, rng.uniform(-3, 3)));
  return v;
}

// Runs `part` (cfg into its own folder) for `at` steps, resumes it from its last.h5 to the
// end, and checks every resumed step's loss against the uninterrupted run's `full`.
// Returns the resuming options (for a refusal with another config).
TrainerOptions stop_and_resume(const TrainConfig& part, int64_t at, const std::vector<double>& full) {
  TrainerOptions o = quiet();
  o.stop_after = at;
  REQUIRE(train_fmodel(part, o).losses.size() == size_t(at));
  TrainerOptions r = quiet();
  r.resume = part.train.out_dir + "/last.h5";
  const TrainSummary rest = train_fmodel(part, r);
  REQUIRE(rest.losses.size() == full.size() - size_t(at));
  for (size_t i = 0; i < rest.losses.size(); ++i) {
    INFO("step " << size_t(at) + i);
    CHECK(rest.losses[i] == full[size_t(at) + i]);
  }
  return r;
}

}  // namespace

TEST_CASE("dist: TreeSum is the complete binary tree over its pushes, bitwise", "[dist]") {
  nn::Rng rng(3);
  const int64_t n = 257;
  std::vector<std::vector<float>> v;
  for (int i = 0; i < 8; ++i) v.push_back(random_vector(n, rng));
  dist::TreeSum t(n);
  for (const auto& x : v) t.push(x.data());
  const std::vector<float> got = t.take();
  int64_t differs_from_sequential = 0;
  for (int64_t j = 0; j < n; ++j) {
    auto at = [&](int i) { return v[size_t(i)][size_t(j)]; };
    const float want = ((at(0) + at(1)) + (at(2) + at(3))) + ((at(4) + at(5)) + (at(6) + at(7)));
    REQUIRE(got[size_t(j)] == want);
    float seq = 0;
    for (int i = 0; i < 8; ++i) seq += at(i);
    differs_from_sequential += seq != want;
  }
  // The association matters (values over six decades): the test would see another tree.
  CHECK(differs_from_sequential > 0);
  // Two subtrees of four, summed apart and then together, give the same: what the ranks do.
  dist::TreeSum a(n), b(n);
  for (int i = 0; i < 4; ++i) a.push(v[size_t(i)].data());
  for (int i = 4; i < 8; ++i) b.push(v[size_t(i)].data());
  const std::vector<float> sa = a.take(), sb = b.take();
  for (int64_t j = 0; j < n; ++j) REQUIRE(sa[size_t(j)] + sb[size_t(j)] == got[size_t(j)]);
  // A count that is not a power of two has no complete tree.
  dist::TreeSum c(n);
  for (int i = 0; i < 3; ++i) c.push(v[size_t(i)].data());
  CHECK(error_of([&] { c.take(); }).find("3 vectors pushed") != std::string::npos);
}

TEST_CASE("dist: a world of one process", "[dist]") {
  const dist::World w(false);
  CHECK(w.rank() == 0);
  CHECK(w.size() == 1);
  CHECK_FALSE(w.distributed());
  std::vector<float> x = {1.5f, -2.f, 3.f};
  w.tree_allreduce(x.data(), 3);
  CHECK(x == std::vector<float>{1.5f, -2.f, 3.f});
  const double d[2] = {4, 5};
  CHECK(w.allgather(d, 2) == std::vector<double>{4, 5});
  CHECK(w.max(7) == 7);
  CHECK(error_of([&] { w.abort("x"); }).find("outside an MPI job") != std::string::npos);
}

TEST_CASE("dist: the chunks of a batch and the config's rule for train.chunk", "[dist]") {
  const dist::World w(false);
  TrainConfig cfg = ci_config(tmp_dir("dist_share"));
  cfg.train.batch = 16;
  cfg.train.chunk = 4;
  const ChunkShare s = ChunkShare::of(cfg, w);
  CHECK(s.chunk == 4);
  CHECK(s.chunks == 4);
  CHECK(s.first == 0);
  CHECK(s.count == 4);
  cfg.train.chunk = 0;
  CHECK(error_of([&] { ChunkShare::of(cfg, w); }).find("train.chunk > 0") != std::string::npos);
  for (int64_t bad : {3, 6}) {  // no divisor; 16 / 6 is not whole, 16 / 3 neither
    cfg.train.chunk = bad;
    CHECK(error_of([&] { cfg.validate(); }).find("0, or a divisor of train.batch that leaves a power of two of chunks, got " + std::to_string(bad)) !=
          std::string::npos);
  }
  cfg.train.batch = 24;
  cfg.train.chunk = 8;  // 3 chunks: not a power of two
  CHECK(error_of([&] { cfg.validate(); }).find("train.chunk") != std::string::npos);
}

TEST_CASE("dist: BatchNorm over chunks: each chunk's statistics, one running update for the batch", "[dist]") {
  const int64_t B = 8, C = 3, L = 5, K = 4;
  nn::Rng rng(11);
  nn::Tensor x = nn::randn({B, C, L}, rng);
  for (int64_t i = 0; i < x.numel(); ++i) x.set(i, x.get(i) * (1 + i % 3) + double(i % 7) * 0.1);
  nn::BatchNorm1d whole(nn::BatchNorm1dOptions{C}), chunked(nn::BatchNorm1dOptions{C});
  whole.train();
  chunked.train();
  (void)whole.forward(x);
  chunked.defer = true;
  for (int64_t k = 0; k < K; ++k) {
    const nn::Tensor part = nn::ops::slice(x, 0, k * (B / K), (k + 1) * (B / K));
    const nn::Tensor y = chunked.forward(part);
    // The chunk is normalised by its own statistics (ghost batch norm).
    const nn::Tensor own = nn::ops::batch_norm(part, chunked.weight, chunked.bias, nn::Tensor(), nn::Tensor(), true);
    for (int64_t i = 0; i < y.numel(); ++i) REQUIRE(y.get(i) == own.get(i));
  }
  // Deferred: the running statistics are untouched until the update.
  CHECK(chunked.running_mean.get(0) == 0.0);
  CHECK(chunked.num_batches_tracked.get(0) == 0.0);
  REQUIRE(chunked.deferred.size() == size_t(K * (2 * C + 1)));
  chunked.update_running_from_chunks(chunked.deferred.data(), K, size_t(2 * C + 1));
  CHECK(chunked.num_batches_tracked.get(0) == whole.num_batches_tracked.get(0));
  for (int64_t c = 0; c < C; ++c) {
    CHECK(chunked.running_mean.get(c) == Approx(whole.running_mean.get(c)).epsilon(1e-5));
    CHECK(chunked.running_var.get(c) == Approx(whole.running_var.get(c)).epsilon(1e-5));
  }
}

TEST_CASE("dist: a chunked run is deterministic, resumes bitwise, and its loss falls", "[dist][trainer]") {
  const std::string dir = tmp_dir("dist_chunked");
  TrainConfig cfg = ci_config(dir);
  cfg.train.chunk = 4;  // 4 chunks of the batch of 16
  cfg.train.steps = 24;
  cfg.train.val_every = 1000;
  cfg.cvae.prev_rollout = 0.5;  // rollouts draw from each chunk's stream
  cfg.augment.imu_noise = 0.5;  // augmentation keyed by the window's place in the batch
  const TrainSummary full = train_fmodel(cfg, quiet());
  REQUIRE(full.losses.size() == 24);
  double first = 0, last = 0;
  for (int i = 0; i < 4; ++i) first += full.losses[size_t(i)], last += full.losses[size_t(20 + i)];
  CHECK(last < first);

  TrainConfig again = cfg;
  again.train.out_dir = dir + "/again";
  const TrainSummary same = train_fmodel(again, quiet());
  CHECK(same.losses == full.losses);

  TrainConfig part = cfg;
  part.train.out_dir = dir + "/part";
  const TrainerOptions r = stop_and_resume(part, 9, full.losses);
  // A checkpoint of another chunk size is another trajectory: refused.
  TrainConfig other = part;
  other.train.chunk = 8;
  other.train.steps = 30;
  CHECK(error_of([&] { train_fmodel(other, r); }).find("gradient chunk") != std::string::npos);
}

TEST_CASE("dist: data.shard: chunk k draws from share k alone; a sharded run is deterministic and resumes bitwise",
          "[dist][trainer]") {
  const std::string dir = tmp_dir("dist_shard");
  TrainConfig cfg = ci_config(dir);
  cfg.data.gen_clip_seconds = 6;  // 6 training clips for 4 shares
  cfg.train.chunk = 4;
  cfg.train.steps = 16;
  cfg.train.val_every = 1000;
  cfg.data.shard = true;
  cfg.cvae.prev_rollout = 0.5;  // the rollout reads the chunk's own share
  cfg.augment.imu_noise = 0.5;
  std::vector<std::string> said;
  DataSource data(cfg, [&](const std::string& s) { said.push_back(s); });
  REQUIRE(data.num_shares() == 4);
  CHECK(data.first_share() == 0);
  // The shares are the dealt clips of the manifest, each share's windows its clips'.
  const std::vector<data::ManifestEntry> entries = data::split_entries(data.dir(), "train");
  const std::vector<int> dealt = data::deal_clips(entries, 4, cfg.data.stride);
  const DataSource::Draw d = data.draw();
  REQUIRE(d.size() == 4);
  int64_t clips = 0, windows = 0;
  std::vector<int64_t> share_windows, share_refs;  // windows at the stride, and at stride 1
  for (int k = 0; k < 4; ++k) {
    data::Batch b;
    nn::Tensor off;
    const data::WindowDataset& ds = data.fill(d, k * cfg.train.chunk, cfg.train.chunk, b, off);
    CHECK(b.size == cfg.train.chunk);
    CHECK(off.shape() == nn::Shape({cfg.train.chunk, model::kNumSegments, 3}));
    std::multiset<std::string> want, got;
    int64_t want_windows = 0;
    for (size_t i = 0; i < entries.size(); ++i)
      if (dealt[i] == k) want.insert(entries[i].subject), want_windows += data::windows_in(entries[i].frames, cfg.data.stride);
    share_windows.push_back(want_windows);
    share_refs.push_back(0);
    for (size_t i = 0; i < entries.size(); ++i)
      if (dealt[i] == k) share_refs.back() += data::windows_in(entries[i].frames, 1);
    for (int c = 0; c < ds.num_clips(); ++c) got.insert(ds.subject(c));
    CHECK(got == want);
    CHECK(ds.size() == want_windows);
    for (int64_t i = 0; i < b.size; ++i) CHECK(b.clip[size_t(i)] < ds.num_clips());
    clips += ds.num_clips();
    windows += ds.size();
  }
  CHECK(clips == int64_t(entries.size()));
  REQUIRE(!said.empty());
  CHECK(said.back().find("dealt into 4 shares") != std::string::npos);
  // 6 clips of one length in 4 shares: two shares have twice the windows of the others.
  CHECK(said.back().find("drawn 2.0x as often") != std::string::npos);
  CHECK(said.back().find("rank 0 reads shares 0-3: " + std::to_string(clips) + " clips, " + std::to_string(windows) +
                         " windows") != std::string::npos);
  // A chunk is one of the shares' chunks, whole.
  data::Batch b;
  nn::Tensor off;
  CHECK(error_of([&] { data.fill(d, 2, cfg.train.chunk, b, off); }).find("not one chunk") != std::string::npos);
  CHECK(error_of([&] { data.next(b, off); }).find("chunk by chunk") != std::string::npos);
  // The statistics: the shares' sums, each share sampling norm_windows / 4 windows.
  nn::Rng r1(1);
  model::FModel net(cfg.model.net, r1);
  const std::vector<float> pose = data.normalise(net);
  const std::vector<double> rows = data.statistic_sums();
  REQUIRE(rows.size() == size_t(4 * DataSource::kStatRow));
  const int64_t each = cfg.data.norm_windows / 4;
  double head_y = 0, counted = 0;
  for (int k = 0; k < 4; ++k) {
    CHECK(rows[size_t(k * DataSource::kStatRow)] ==
          double(std::min(each, share_windows[size_t(k)]) * data::kWindow));
    CHECK(rows[size_t((k + 1) * DataSource::kStatRow - 1)] == double(std::min(each, share_refs[size_t(k)])));
    head_y += rows[size_t(k * DataSource::kStatRow + data::NormSums::kRow + 1)];
    counted += rows[size_t((k + 1) * DataSource::kStatRow - 1)];
  }
  CHECK(pose[1] == float(head_y / counted));

  const TrainSummary full = train_fmodel(cfg, quiet());
  REQUIRE(full.losses.size() == 16);
  TrainConfig again = cfg;
  again.train.out_dir = dir + "/again";
  CHECK(train_fmodel(again, quiet()).losses == full.losses);
  TrainConfig unsharded = cfg;
  unsharded.data.shard = false;
  unsharded.train.out_dir = dir + "/unsharded";
  CHECK(train_fmodel(unsharded, quiet()).losses != full.losses);  // another batch order
  TrainConfig part = cfg;
  part.train.out_dir = dir + "/part";
  const TrainerOptions r = stop_and_resume(part, 7, full.losses);
  // Resuming with another data.shard is another trajectory: refused.
  TrainConfig other = part;
  other.data.shard = false;
  other.train.steps = 20;
  CHECK(error_of([&] { train_fmodel(other, r); }).find("data sharding") != std::string::npos);
  // Too many chunks for the clips: a share would be empty.
  TrainConfig many = cfg;
  many.train.chunk = 1;  // 16 shares of 6 clips
  many.train.out_dir = dir + "/many";
  CHECK(error_of([&] { DataSource(many, quiet().log); }).find("gets none; use fewer chunks") != std::string::npos);
  TrainConfig no_chunk = cfg;
  no_chunk.train.chunk = 0;
  CHECK(error_of([&] { DataSource(no_chunk, quiet().log); }).find("data.shard needs train.chunk > 0") !=
        std::string::npos);
}
