// The online protocol's plumbing: targets, head features and the reconstruction agree, so
// a prediction equal to the ground truth scores zero; frame changes are exact.
#include <catch2/catch.hpp>

#include <cmath>

#include "data/features.h"
#include "data/synth.h"
#include "model/reconstruct.h"
#include "train/evaluate.h"

using namespace diva;
using namespace diva::train;

TEST_CASE("evaluate: ground truth through the reconstruction scores (near) zero", "[evaluate]") {
  nn::Rng rng(3);
  data::Subject subj = data::sample_subject("s00", rng);
  data::GenClipOptions go;
  go.seconds = 4;
  data::Clip clip = data::generate_clip(subj, {data::Category::Walk, data::Category::Squat}, 5, go, "c");
  data::FrameTable ft(clip);
  MetricAccumulator acc(clip.fps);
  acc.begin_sequence();
  std::vector<float> x(data::kWindow * data::kFeatureDim), y(data::kWindow * data::kFullDim);
  for (int64_t s = 0; s + data::kRawWindow <= clip.frames; s += 7) {
    const data::WindowFrames wf = data::reference_frames(ft, s);
    data::window_features(ft, s, wf.proj, x.data());
    data::window_targets(ft, s, wf.proj, y.data(), nullptr);
    const float* last = y.data() + (data::kWindow - 1) * data::kFullDim;
    const float* xl = x.data() + (data::kWindow - 1) * data::kFeatureDim;
    const model::Pose rec = model::reconstruct_pose(last, model::Vec3(xl[0], xl[1], xl[2]), clip.offsets);
    acc.add(rec, model::pose_from_vector(last), nullptr, nullptr);
  }
  const Metrics m = acc.result();
  INFO("MPPE " << m.mppe << " MJPE " << m.mjpe << " MJRE " << m.mjre);
  CHECK(m.mppe < 0.05);   // cm: float storage of the targets only
  CHECK(m.mjpe < 0.05);
  CHECK(m.mjre < 0.05);   // degrees
}

TEST_CASE("evaluate: the baseline arch, oracle contacts and the acceleration source", "[evaluate][baseline]") {
  nn::Rng rng(4);
  data::Subject subj = data::sample_subject("s01", rng);
  data::GenClipOptions go;
  go.seconds = 2;
  const data::Clip clip = data::generate_clip(subj, {data::Category::Walk}, 6, go, "c");
  model::NetOptions o;
  o.dim = 16;
  o.heads = 2;
  o.layers = 1;
  o.ff = 32;
  o.latent = 8;
  o.dec_hidden = 8;
  o.dec_kernel = 9;
  OnlineOptions oo;
  oo.max_frames = 30;

  for (const model::Arch arch : {model::Arch::Regress, model::Arch::AvatarPoser}) {
    INFO(model::arch_name(arch));
    o.arch = arch;
    model::FModel base(o, rng);
    const OnlineResult rb = evaluate_online(base, {&clip}, oo);
    CHECK(rb.blend.result().frames == 30);
    CHECK(rb.proj.result().frames == 0);
    CHECK(std::isnan(rb.blend.result().contact_acc));     // no contacts predicted
    CHECK(std::isfinite(rb.blend.result().contact_prior)); // but the prior is the data's
    CHECK(std::isfinite(rb.blend.result().mjpe));
  }
  for (const model::Streams st : {model::Streams::Proj, model::Streams::Traj}) {
    INFO(model::streams_name(st));
    o.arch = model::Arch::DivaTrack;
    o.streams = st;
    model::FModel one(o, rng);
    const OnlineResult r1 = evaluate_online(one, {&clip}, oo);
    CHECK(r1.blend.result().frames == 30);
    CHECK(r1.proj.result().frames == (st == model::Streams::Proj ? 30 : 0));
    CHECK(r1.traj.result().frames == (st == model::Streams::Traj ? 30 : 0));
    // The model's output is its one stream's: the same errors.
    const Metrics a = r1.blend.result(), b = (st == model::Streams::Proj ? r1.proj : r1.traj).result();
    CHECK(a.mjre == Approx(b.mjre).epsilon(1e-6));
    CHECK(a.contact_acc == Approx(b.contact_acc).epsilon(1e-9));
  }
  o.streams = model::Streams::Both;

  o.arch = model::Arch::DivaTrack;
  model::FModel div(o, rng);
  const Metrics plain = evaluate_online(div, {&clip}, oo).blend.result();
  CHECK(plain.frames == 30);
  CHECK(std::isfinite(plain.contact_acc));
  OnlineOptions oracle = oo;
  oracle.oracle_contacts = true;
  const Metrics mo = evaluate_online(div, {&clip}, oracle).blend.result();
  CHECK(mo.mjpe != plain.mjpe);  // the L-Model saw other contacts
  OnlineOptions nofb = oo;
  nofb.feedback = false;
  OnlineOptions gthist = oo;
  gthist.oracle_history = true;
  const OnlineResult fb = evaluate_online(div, {&clip}, oo);
  const OnlineResult rf = evaluate_online(div, {&clip}, nofb), rg = evaluate_online(div, {&clip}, gthist);
  CHECK(rf.blend.result().mljpe != plain.mljpe);  // the L-Model saw another history: none
  CHECK(rg.blend.result().mljpe != plain.mljpe);  // the ground truth's
  CHECK(rg.blend.result().mljpe != rf.blend.result().mljpe);
  // In a stream the history reaches only the L-Model's lower body, not the UC's upper body.
  CHECK(rg.proj.result().mujpe == Approx(fb.proj.result().mujpe).epsilon(1e-9));
  CHECK(rg.proj.result().mljpe != fb.proj.result().mljpe);
  OnlineOptions noacc = oo;
  noacc.features.accel = model::AccelSource::None;
  const Metrics mn = evaluate_online(div, {&clip}, noacc).blend.result();
  CHECK(mn.mjpe != plain.mjpe);  // the inputs differ
}
