// The gait-coherence checks (issue 14): the generator passes each, and each fails on a clip
// broken in exactly the way it is meant to catch (so no check is vacuous).
#include <catch2/catch.hpp>

#include <cmath>
#include <map>

#include "data/gait_quality.h"
#include "data/synth.h"
#include "model/rotation.h"

using namespace diva::data;
using namespace diva::model;

namespace {

// Two subjects, every category at least once, plus a stretch of plain locomotion.
const std::vector<Clip>& clips() {
  static const std::vector<Clip> c = [] {
    std::vector<Clip> v;
    std::vector<Category> every;
    for (int k = 0; k < kNumCategories; ++k) every.push_back(Category(k));
    const std::vector<Category> loco = {Category::Walk,   Category::Jog,          Category::Run,
                                        Category::Walk,   Category::WalkBackward, Category::PaceChange,
                                        Category::Kick,   Category::KneeLift,     Category::Jump};
    for (uint64_t s : {21, 22}) {
      diva::nn::Rng rng(s);
      const Subject subj = sample_subject("g" + std::to_string(s), rng);
      GenClipOptions opt;
      opt.seconds = 170;
      v.push_back(generate_clip(subj, every, s, opt, "every"));
      opt.seconds = 70;
      v.push_back(generate_clip(subj, loco, s + 100, opt, "loco"));
    }
    return v;
  }();
  return c;
}

std::map<std::string, GaitCheck> run(const std::vector<Clip>& cs) {
  std::vector<const Clip*> p;
  for (const auto& c : cs) p.push_back(&c);
  std::map<std::string, GaitCheck> m;
  for (const auto& g : gait_quality(p)) m[g.name] = g;
  return m;
}

bool in(const Clip& c, int64_t t, const char* cat) { return c.category_names[size_t(c.category[size_t(t)])] == cat; }

}  // namespace

TEST_CASE("gait quality: the generator passes every check", "[synth][gait]") {
  std::vector<const Clip*> p;
  for (const auto& c : clips()) p.push_back(&c);
  const auto checks = gait_quality(p);
  INFO(format_gait_quality(checks));
  for (const auto& g : checks) {
    INFO(g.name << " = " << g.value << " over " << g.count);
    CHECK(g.applies());
    CHECK(g.pass());
  }
  CHECK(gait_quality_passes(checks));
}

TEST_CASE("gait quality: swapped wrists break the arm/leg anti-phase", "[synth][gait]") {
  std::vector<Clip> cs = clips();
  for (auto& c : cs)
    for (int64_t t = 0; t < c.frames; ++t) {
      const Vec3 l = c.pos(t, LeftHand), r = c.pos(t, RightHand);
      c.set_pos(t, LeftHand, r), c.set_pos(t, RightHand, l);
    }
  const auto m = run(cs);
  INFO("mean " << m.at("arm_leg_antiphase_mean").value << " worst " << m.at("arm_leg_antiphase_worst").value);
  CHECK(!m.at("arm_leg_antiphase_mean").pass());
  CHECK(!m.at("arm_leg_antiphase_worst").pass());
}

TEST_CASE("gait quality: swapped contact labels break sway and strike side", "[synth][gait]") {
  std::vector<Clip> cs = clips();
  for (auto& c : cs)
    for (int64_t t = 0; t < c.frames; ++t) std::swap(c.contacts[size_t(t) * 2], c.contacts[size_t(t) * 2 + 1]);
  const auto m = run(cs);
  INFO("sway " << m.at("sway_stance_mean").value << " strike side " << m.at("strike_lateral_side").value);
  CHECK(!m.at("sway_stance_mean").pass());
  CHECK(!m.at("sway_stance_worst").pass());
  CHECK(!m.at("strike_lateral_side").pass());
}

TEST_CASE("gait quality: still wrists in kicks fail the counter-motion check", "[synth][gait]") {
  std::vector<Clip> cs = clips();
  for (auto& c : cs) {
    Vec3 rel[2] = {Vec3::Zero(), Vec3::Zero()};
    bool have = false;
    for (int64_t t = 0; t < c.frames; ++t) {
      if (!in(c, t, "kick") && !in(c, t, "knee_lift")) {
        have = false;
        continue;
      }
      const Mat3 R = rot_y(yaw_of(c.rot(t, Pelvis)));
      for (int k = 0; k < 2; ++k) {
        const int w = k == 0 ? LeftHand : RightHand;
        if (!have) rel[k] = R.transpose() * (c.pos(t, w) - c.pos(t, Pelvis));
        c.set_pos(t, w, c.pos(t, Pelvis) + R * rel[k]);
      }
      have = true;
    }
  }
  const auto m = run(cs);
  INFO("counter-motion " << m.at("kick_counter_motion").value);
  CHECK(!m.at("kick_counter_motion").pass());
}

TEST_CASE("gait quality: a head locked to the pelvis fails the look-around check", "[synth][gait]") {
  std::vector<Clip> cs = clips();
  for (auto& c : cs)
    for (int64_t t = 0; t < c.frames; ++t)
      c.set_quat(t, Head, matrix_to_quat(rot_y(yaw_of(c.rot(t, Pelvis)))));
  const auto m = run(cs);
  INFO("p95 " << m.at("head_yaw_walk_p95").value);
  CHECK(!m.at("head_yaw_walk_p95").pass());
  // A head that flips half a turn in one frame is beyond any physical yaw rate.
  std::vector<Clip> flip = clips();
  Clip& c = flip[0];
  c.set_quat(c.frames / 2, Head, matrix_to_quat(rot_y(yaw_of(c.rot(c.frames / 2, Head)) + 1.5)));
  CHECK(!run(flip).at("head_yaw_rate_max").pass());
}

TEST_CASE("gait quality: accelerations beyond the physical bounds fail", "[synth][gait]") {
  std::vector<Clip> cs = clips();
  const int hs = cs[0].sensor_index("Head"), ls = cs[0].sensor_index("LeftHand");
  int64_t jt = -1;
  for (int64_t t = 0; t < cs[0].frames && jt < 0; ++t)
    if (in(cs[0], t, "jump")) jt = t;
  REQUIRE(jt >= 0);
  jt += int64_t(cs[0].fps);  // inside the trimmed segment
  cs[0].set_acc(jt, hs, Vec3(0, 70, 0));
  cs[0].set_acc(10, ls, Vec3(0, 0, 200));
  const auto m = run(cs);
  CHECK(!m.at("jump_head_acc_peak").pass());
  CHECK(!m.at("head_acc_peak").pass());
  CHECK(!m.at("hand_acc_peak").pass());
  // A "jump" without motion has no flight and landing.
  std::vector<Clip> flat = clips();
  for (auto& c : flat)
    for (int64_t t = 0; t < c.frames; ++t)
      if (in(c, t, "jump")) c.set_acc(t, hs, Vec3::Zero());
  CHECK(!run(flat).at("jump_head_acc_min").pass());
}

TEST_CASE("gait quality: absent categories are n/a, not failures", "[synth][gait]") {
  diva::nn::Rng rng(3);
  GenClipOptions opt;
  opt.seconds = 10;
  const Clip c = generate_clip(sample_subject("s", rng), {Category::Idle}, 3, opt, "idle");
  const auto checks = gait_quality({&c});
  for (const auto& g : checks)
    if (g.name.rfind("arm_leg", 0) == 0 || g.name.rfind("jump", 0) == 0 || g.name == "head_yaw_walk_p95")
      CHECK(!g.applies());
  CHECK(format_gait_quality(checks).find("n/a") != std::string::npos);
}
