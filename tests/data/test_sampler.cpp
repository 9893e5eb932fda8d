// EpochSampler: the seeded epoch order BatchSampler and the calibration training share.
#include <catch2/catch.hpp>

#include <algorithm>
#include <set>
#include <vector>

#include "data/synth.h"
#include "data/windows.h"
#include "support/helpers.h"

using namespace diva::data;
using diva::test::error_of;

TEST_CASE("sampler: every epoch is a seeded permutation, with drop_last, skip and the seed", "[windows][sampler]") {
  const int64_t n = 11, batch = 4;
  EpochSampler s(n, batch, 9), same(n, batch, 9), other(n, batch, 10);
  CHECK(s.batches_per_epoch() == 2);  // drop_last: 8 of the 11 items per epoch
  std::vector<int64_t> first_epoch, other_epoch;
  for (int e = 0; e < 3; ++e) {
    std::set<int64_t> seen;
    for (int k = 0; k < 2; ++k) {
      const EpochSampler::Draw d = s.next(), d2 = same.next(), d3 = other.next();
      REQUIRE(d.count == batch);
      CHECK(std::equal(d.indices, d.indices + d.count, d2.indices));  // the same seed: the same order
      for (int64_t i = 0; i < d.count; ++i) {
        CHECK(seen.insert(d.indices[i]).second);  // no item twice in an epoch
        CHECK((d.indices[i] >= 0 && d.indices[i] < n));
        if (e == 0) first_epoch.push_back(d.indices[i]), other_epoch.push_back(d3.indices[i]);
      }
    }
    CHECK(s.epoch() == e);
  }
  CHECK(first_epoch != other_epoch);
  CHECK(s.batches() == 6);
  // skip(k) leaves the sampler where k next() calls do.
  EpochSampler skipped(n, batch, 9);
  skipped.skip(6);
  EpochSampler walked(n, batch, 9);
  for (int k = 0; k < 6; ++k) (void)walked.next();
  const EpochSampler::Draw a = skipped.next(), b = walked.next();
  CHECK(std::equal(a.indices, a.indices + a.count, b.indices));
  CHECK(skipped.epoch() == walked.epoch());
  // Without drop_last the last batch of an epoch is short, and every item comes once.
  EpochSampler all(n, batch, 9, true, false);
  CHECK(all.batches_per_epoch() == 3);
  std::vector<int64_t> got;
  for (int k = 0; k < 3; ++k) {
    const EpochSampler::Draw d = all.next();
    got.insert(got.end(), d.indices, d.indices + d.count);
  }
  std::sort(got.begin(), got.end());
  for (int64_t i = 0; i < n; ++i) CHECK(got[size_t(i)] == i);
  // Unshuffled: 0, 1, 2, ...
  EpochSampler ordered(n, batch, 9, false);
  const EpochSampler::Draw o = ordered.next();
  for (int64_t i = 0; i < o.count; ++i) CHECK(o.indices[i] == i);
  CHECK(error_of([] { EpochSampler(3, 4, 1); }).find("3 items, fewer than one batch of 4") != std::string::npos);
  CHECK(error_of([] { EpochSampler(3, 0, 1); }).find("batch size must be >= 1") != std::string::npos);
}

TEST_CASE("sampler: deal_clips gives fixed shares of about equal windows, from the manifest alone", "[windows][sampler]") {
  auto entry = [](int64_t frames) {
    ManifestEntry e;
    e.frames = frames;
    return e;
  };
  CHECK(windows_in(29, 1) == 0);
  CHECK(windows_in(30, 1) == 1);
  CHECK(windows_in(1080, 4) == (1080 - 30) / 4 + 1);
  // Longest first, each to the share with the fewest windows (then clips, then index).
  const std::vector<ManifestEntry> es = {entry(130), entry(1030), entry(530), entry(330), entry(230), entry(630)};
  const std::vector<int> s = deal_clips(es, 2, 1);
  REQUIRE(s.size() == es.size());
  // 1001 -> 0; 601 -> 1; 501 -> 1 (1102); 301 -> 0 (1302); 201 -> 1 (1303); 101 -> 0 (1403).
  CHECK(s == std::vector<int>({0, 0, 1, 0, 1, 1}));
  CHECK(deal_clips(es, 2, 1) == s);
  // Every share gets clips while there are enough; the window counts stay within one clip.
  const std::vector<int> four = deal_clips(es, 4, 1);
  std::vector<int64_t> w(4, 0);
  for (size_t i = 0; i < es.size(); ++i) w[size_t(four[i])] += windows_in(es[i].frames, 1);
  CHECK(*std::min_element(w.begin(), w.end()) > 0);
  CHECK(*std::max_element(w.begin(), w.end()) - *std::min_element(w.begin(), w.end()) <= 1001);
  // Unknown lengths (0 frames): dealt round robin by the clip count.
  const std::vector<ManifestEntry> none(7, entry(0));
  CHECK(deal_clips(none, 3, 1) == std::vector<int>({0, 1, 2, 0, 1, 2, 0}));
  CHECK(deal_clips(es, 1, 1) == std::vector<int>(es.size(), 0));
  CHECK(error_of([&] { deal_clips(es, 0, 1); }).find("shares must be >= 1") != std::string::npos);
}
