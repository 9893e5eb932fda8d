// divadata compare (issue 13): distribution distances between datasets.
#include <catch2/catch.hpp>

#include <cmath>

#include "data/compare.h"
#include "data/derive.h"
#include "data/synth.h"

using namespace diva::data;

namespace {

Clip gen(uint64_t seed, std::vector<Category> plan, double seconds = 20) {
  diva::nn::Rng rng(seed);
  GenClipOptions o;
  o.seconds = seconds;
  return generate_clip(sample_subject("s", rng), plan, seed, o, "c" + std::to_string(seed));
}

const ComparisonRow& row(const Comparison& c, const std::string& name) {
  for (const auto& r : c.rows)
    if (r.name == name) return r;
  FAIL("no row " << name);
  return c.rows.front();
}

}  // namespace

TEST_CASE("compare: Wasserstein-1 and percentiles of samples", "[compare]") {
  CHECK(wasserstein1({0, 1, 2, 3}, {0, 1, 2, 3}) == 0.0);
  CHECK(wasserstein1({0, 1, 2, 3}, {2, 3, 4, 5}) == Approx(2.0));  // a shift by 2
  CHECK(wasserstein1({0, 0, 1, 1}, {0.5}) == Approx(0.5));
  CHECK(percentile({3, 1, 2}, 50) == 2.0);
  CHECK(percentile({0, 10}, 95) == Approx(9.5));
  CHECK(std::isnan(percentile({}, 50)));
}

TEST_CASE("compare: a dataset is at distance 0 from itself and far from another kind of motion", "[compare]") {
  const Clip walk1 = gen(1, {Category::Walk, Category::Jog}), walk2 = gen(2, {Category::Walk, Category::Jog});
  const Clip still = gen(3, {Category::Idle, Category::Gestures});
  const DatasetStats a = dataset_stats({&walk1}), a2 = dataset_stats({&walk2}), b = dataset_stats({&still});
  const Comparison self = compare_datasets(a, a);
  for (const auto& r : self.rows) CHECK(r.w1 == 0.0);
  const Comparison near = compare_datasets(a, a2), far = compare_datasets(a, b);
  INFO(format_comparison(far, "walk", "still", a, b));
  CHECK(near.mean_w1_rel < far.mean_w1_rel);
  CHECK(row(far, "pelvis_speed").w1 > 0.8);               // walking and jogging against standing
  CHECK(!row(near, "step_frequency").empty);
  CHECK(row(far, "step_frequency").empty);                // standing has no locomotion window
  CHECK(row(far, "pelvis_speed").a[1] > 0.7);
  CHECK(row(far, "pelvis_speed").b[1] < 0.2);
  CHECK(row(near, "step_frequency").a[1] == Approx(row(near, "step_frequency").b[1]).margin(0.6));
  CHECK(row(far, "knee").a[0] < row(far, "knee").b[0]);  // knees bend more in gait
  // Accelerations derived from positions move the acc-RMS rows only.
  Clip derived = walk1;
  derive_free_acc(derived);
  const Comparison d = compare_datasets(a, dataset_stats({&derived}));
  CHECK(row(d, "pelvis_speed").w1 == 0.0);
  CHECK(row(d, "knee").w1 == 0.0);
  CHECK(row(d, "acc_rms_head").w1 > 0.0);
  const std::string text = format_comparison(far, "walk", "still", a, b);
  CHECK(text.find("step_frequency") != std::string::npos);
  CHECK(text.find("(no sample)") != std::string::npos);
}
