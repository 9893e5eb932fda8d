// EpochSampler: the seeded epoch order BatchSampler and the calibration training share.
#include <catch2/catch.hpp>

#include <algorithm>
#include <set>
#include <vector>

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
