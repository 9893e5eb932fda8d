// The synthetic generator's quality, tested rather than assumed (issue 3 §4).
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <set>

#include "data/quality.h"
#include "data/synth.h"
#include "data/windows.h"
#include "model/skeleton.h"

using namespace diva::data;

namespace {

// Every category once, a few seconds each, for one subject.
std::vector<Category> all_categories() {
  std::vector<Category> v;
  for (int k = 0; k < kNumCategories; ++k) v.push_back(Category(k));
  return v;
}

const Clip& shared_clip() {
  static const Clip clip = [] {
    diva::nn::Rng rng(7);
    const Subject s = sample_subject("s00", rng);
    GenClipOptions opt;
    opt.seconds = 170;  // long enough for every category once
    return generate_clip(s, all_categories(), 42, opt, "quality");
  }();
  return clip;
}

}  // namespace

TEST_CASE("synth: generated clip is valid and covers every category", "[synth]") {
  const Clip& c = shared_clip();
  REQUIRE_NOTHROW(validate_clip(c, "generated"));
  std::set<int> seen(c.category.begin(), c.category.end());
  CHECK(int(seen.size()) == kNumCategories);
  CHECK(c.has_calibration());
}

// Issue 13: the generator's body is in MVN v4's convention, as measured in real MVNX v4
// identity frames (Xsens Z-up axes, x forward, y left).
TEST_CASE("synth: identity orientations are the T-pose of MVN v4, the calibration T-pose is near identity", "[synth]") {
  using namespace diva::model;
  const Clip& c = shared_clip();
  CHECK(check_convention(c.offsets).ok);
  Rotations I;
  I.fill(Mat3::Identity());
  const Positions P = positions_from_global(Vec3::Zero(), I, c.offsets);
  auto xs = [&](int a, int b) { return yup_to_xsens(Vec3(P[size_t(a)] - P[size_t(b)])); };
  const double fore = c.offsets.row(RightForeArm).norm();
  CHECK((xs(RightForeArm, RightUpperArm) - Vec3(0, -fore, 0)).norm() < 1e-9);  // along -y (the right)
  CHECK((xs(LeftForeArm, LeftUpperArm) - Vec3(0, fore, 0)).norm() < 1e-9);
  CHECK(xs(RightLowerLeg, RightUpperLeg).normalized().z() == Approx(-1.0));  // legs along -z
  const Vec3 toe = xs(RightToe, RightFoot);
  CHECK(toe.x() > 0.1);   // forward
  CHECK(toe.z() < 0.0);   // and below
  CHECK(xs(Head, Pelvis).normalized().z() == Approx(1.0));
  // The first calibration pose is the T-pose: every orientation within a few degrees of
  // the subject's heading (the jitter of the pose; the legs stand with soft knees).
  REQUIRE(c.has_calibration());
  const Mat3 heading = rot_y(yaw_of(quat_to_matrix(Quat(&c.calib_orientations[size_t(Pelvis) * 4]))));
  for (int j = 0; j < kNumSegments; ++j) {
    const Mat3 R = quat_to_matrix(Quat(&c.calib_orientations[size_t(j) * 4]));
    INFO(segment_names()[size_t(j)]);
    CHECK(rotation_angle_between(R, heading) * 180 / 3.14159265 < (j >= RightUpperLeg ? 20.0 : 12.0));
  }
}

TEST_CASE("synth: quality checks", "[synth]") {
  const ClipQuality q = clip_quality(shared_clip());
  INFO("max contact speed " << q.max_contact_speed << " m/s, bone error " << q.max_bone_error
                            << " m, min foot height " << q.min_foot_height << " m, acc low-freq rel error "
                            << q.acc_lowfreq_rel_error << ", strike energy ratio " << q.strike_energy_ratio
                            << " over " << q.strikes << " strikes");
  CHECK(q.max_contact_speed < 0.02);
  CHECK(q.max_bone_error < 1e-6);
  CHECK(q.min_foot_height > -0.01);
  CHECK(q.acc_lowfreq_rel_error < 0.1);
  CHECK(q.strikes > 50);
}

TEST_CASE("synth: head acceleration carries heel-strike transients in locomotion", "[synth]") {
  // Locomotion is where the transients matter (§4.4). Jumps and flight phases carry their
  // own large, real accelerations, so a mixed clip's ratio is lower; we report both.
  for (uint64_t seed : {1, 2, 3}) {
    diva::nn::Rng rng(seed);
    const Subject s = sample_subject("s", rng);
    GenClipOptions opt;
    opt.seconds = 60;
    const Clip c = generate_clip(s, {Category::Walk, Category::Jog, Category::Run, Category::PaceChange,
                                     Category::WalkBackward, Category::SideStep, Category::CrouchWalk},
                                 seed, opt, "loco");
    const ClipQuality q = clip_quality(c);
    INFO("seed " << seed << ": strike energy ratio " << q.strike_energy_ratio << " over " << q.strikes << " strikes");
    CHECK(q.strikes > 60);
    CHECK(q.strike_energy_ratio > 2.0);
    CHECK(q.max_contact_speed < 0.02);
  }
  const ClipQuality mixed = clip_quality(shared_clip());
  INFO("mixed clip ratio " << mixed.strike_energy_ratio);
  CHECK(mixed.strike_energy_ratio > 1.2);
}

TEST_CASE("synth: heights follow the truncated normal of §3.9", "[synth]") {
  diva::nn::Rng rng(11);
  const int n = 20000;
  double sum = 0, sum2 = 0, lo = 1e9, hi = 0;
  for (int i = 0; i < n; ++i) {
    const double h = sample_height_cm(rng);
    sum += h, sum2 += h * h, lo = std::min(lo, h), hi = std::max(hi, h);
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  // N(173.77, 8.98^2) truncated to [159, 192]: mean 174.28, sd 7.53 (closed form).
  INFO("mean " << mean << " sd " << sd << " range " << lo << " - " << hi);
  CHECK(lo >= 159.0);
  CHECK(hi <= 192.0);
  CHECK(std::abs(mean - 174.28) < 0.25);
  CHECK(std::abs(sd - 7.53) < 0.15);
}

TEST_CASE("synth: the default skeleton is the average subject, 173.77 cm, unit proportions", "[synth]") {
  using namespace diva::model;
  const Offsets o = default_skeleton();
  // Standing in the T-pose (identity global rotations), pelvis at the origin: the head's
  // origin is 0.88 H above the ground and the ankle 0.039 H (the generator's anthropometry).
  Rotations tpose;
  tpose.fill(Mat3::Identity());
  const Positions p = positions_from_global(Vec3::Zero(), tpose, o);
  const double H = kMeanHeightCm / 100;
  CHECK(std::abs(p[Head].y() - p[LeftFoot].y() - (0.88 - 0.039) * H) < 1e-12);
  CHECK(std::abs(p[Head].y() - p[RightFoot].y() - (0.88 - 0.039) * H) < 1e-12);
  // Unit proportions: upper arm 0.186 H and forearm 0.146 H, in line in the T-pose, both sides.
  CHECK(std::abs((p[LeftHand] - p[LeftUpperArm]).norm() - (0.186 + 0.146) * H) < 1e-12);
  CHECK(std::abs((p[RightHand] - p[RightUpperArm]).norm() - (0.186 + 0.146) * H) < 1e-12);
  CHECK(o.row(0).isZero());
}

TEST_CASE("synth: deterministic for a seed", "[synth]") {
  diva::nn::Rng r1(5), r2(5);
  const Subject a = sample_subject("a", r1), b = sample_subject("a", r2);
  GenClipOptions opt;
  opt.seconds = 8;
  const Clip c1 = generate_clip(a, {Category::Walk, Category::Kick}, 9, opt, "x");
  const Clip c2 = generate_clip(b, {Category::Walk, Category::Kick}, 9, opt, "x");
  CHECK(c1.positions == c2.positions);
  CHECK(c1.free_acc == c2.free_acc);
  CHECK(c1.contacts == c2.contacts);
  const Clip c3 = generate_clip(a, {Category::Walk, Category::Kick}, 10, opt, "x");
  CHECK(c1.positions != c3.positions);
}

TEST_CASE("synth: subjects vary in proportions, bones stay constant", "[synth]") {
  diva::nn::Rng rng(3);
  const Subject a = sample_subject("a", rng), b = sample_subject("b", rng);
  const double ra = a.offsets.row(diva::model::LeftLowerLeg).norm() / a.height;
  const double rb = b.offsets.row(diva::model::LeftLowerLeg).norm() / b.height;
  CHECK(std::abs(ra - rb) > 1e-4);
}

TEST_CASE("manifest: a folder of recordings becomes a dataset split by subject", "[synth][manifest]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "diva_manifest_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  GenClipOptions opt;
  opt.seconds = 2;
  const char* subjects[] = {"alice", "bob", "carol", "alice"};
  for (int i = 0; i < 4; ++i) {
    diva::nn::Rng r(uint64_t(40 + i));
    Clip c = generate_clip(sample_subject(subjects[i], r), {Category::Walk}, uint64_t(i), opt, "rec");
    write_clip((dir / ("take_" + std::to_string(i) + ".h5")).string(), c);
  }
  const auto entries = build_manifest(dir.string(), {"bob"}, {"carol"});
  REQUIRE(entries.size() == 4);
  CHECK(entries[0].file == "take_0.h5");
  CHECK(entries[0].split == "train");
  CHECK(entries[1].split == "test");
  CHECK(entries[2].split == "val");
  CHECK(entries[3].split == "train");
  CHECK(entries[1].frames > 0);
  CHECK(entries[1].categories == std::vector<std::string>{"walk"});
  // The written manifest reads back the same.
  const auto back = read_manifest((dir / "manifest.tsv").string());
  REQUIRE(back.size() == 4);
  for (size_t i = 0; i < 4; ++i) {
    CHECK(back[i].file == entries[i].file);
    CHECK(back[i].split == entries[i].split);
    CHECK(back[i].subject == entries[i].subject);
  }
  // Errors name the problem.
  CHECK_THROWS_WITH(build_manifest(dir.string(), {"dave"}, {}), Catch::Contains("subject 'dave' has no clip"));
  CHECK_THROWS_WITH(build_manifest(dir.string(), {"bob"}, {"bob"}), Catch::Contains("both test and validation"));
  CHECK(!entries[0].partial_body);
  // Every subject held out: an evaluation-only dataset (issue 13), and training on it
  // stops at its empty train split with a message.
  const auto eval_only = build_manifest(dir.string(), {"alice", "bob", "carol"}, {});
  for (const auto& e : eval_only) CHECK(e.split == "test");
  CHECK(load_split(dir.string(), "test").size() == 4);
  CHECK_THROWS_WITH(load_split(dir.string(), "train"), Catch::Contains("no clip in split 'train'"));
  // A partial-body recording is marked in what build_manifest returns (divadata prints it).
  {
    Clip c = read_clip((dir / "take_1.h5").string());
    c.partial_body = true;
    write_clip((dir / "take_1.h5").string(), c);
    const auto marked = build_manifest(dir.string(), {"bob"}, {});
    CHECK(marked[1].partial_body);
    CHECK(!marked[0].partial_body);
  }
  const fs::path empty = dir / "empty";
  fs::create_directories(empty);
  CHECK_THROWS_WITH(build_manifest(empty.string(), {}, {}), Catch::Contains("no .h5 clip files"));
  fs::remove_all(dir);
}
