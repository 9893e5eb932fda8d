// Tracker CSV in, pose CSV, BVH and clips out: formats parse back to what was written.
#include <catch2/catch.hpp>

#include <cstdio>
#include <fstream>
#include <sstream>

#include "data/import.h"
#include "runtime/motion_io.h"
#include "runtime/runtime_fixtures.h"

using namespace diva;

namespace {

std::string tmp(const std::string& name) { return std::string(DIVA_BINARY_DIR) + "/test_runtime_" + name; }

// The predicted motion of the generated clip under the untrained model.
runtime::PoseSequence predicted(size_t frames) {
  const data::Clip& clip = diva::test::runtime_clip();
  Tracker tr = Tracker::from_file(diva::test::untrained_checkpoint());
  double off[kTrackerJoints][3];
  for (int j = 0; j < kTrackerJoints; ++j)
    for (int k = 0; k < 3; ++k) off[j][k] = clip.offsets(j, k);
  tr.set_skeleton(off);
  runtime::PoseSequence seq;
  seq.fps = clip.fps;
  seq.skeleton = clip.offsets;
  const std::vector<TrackerFrame> in = runtime::frames_from_clip(clip);
  for (size_t t = 0; t < frames; ++t) seq.poses.push_back(tr.push(in[t]));
  return seq;
}

// A deliberately small BVH reader, independent of data::import_bvh: joint names in
// hierarchy order, channel count, frame count and the numbers of every frame line.
struct Bvh {
  std::vector<std::string> joints;
  int channels = 0, frames = 0;
  double frame_time = 0;
  std::vector<std::vector<double>> motion;
};
Bvh read_bvh_small(const std::string& path) {
  std::ifstream f(path);
  Bvh b;
  std::string tok;
  int depth = 0;
  while (f >> tok && tok != "MOTION") {
    if (tok == "ROOT" || tok == "JOINT") {
      f >> tok;
      b.joints.push_back(tok);
    } else if (tok == "CHANNELS") {
      int n = 0;
      f >> n;
      b.channels += n;
    } else if (tok == "{") {
      ++depth;
    } else if (tok == "}") {
      --depth;
    }
  }
  REQUIRE(depth == 0);
  f >> tok >> b.frames >> tok >> tok >> b.frame_time;  // Frames: N  Frame Time: dt
  std::string line;
  std::getline(f, line);
  while (std::getline(f, line)) {
    std::istringstream ls(line);
    std::vector<double> v;
    double x;
    while (ls >> x) v.push_back(x);
    if (!v.empty()) b.motion.push_back(v);
  }
  return b;
}

}  // namespace

TEST_CASE("motion io: tracker CSV round trip, headers, missing devices and bad lines", "[runtime][io]") {
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(diva::test::runtime_clip());
  TrackerFrame f = frames[17], g;
  f.device[2].valid = 0;
  std::string err;
  REQUIRE(runtime::parse_tracker_csv(runtime::format_tracker_csv(f), g, &err));
  CHECK(err.empty());
  CHECK(g.time == Approx(f.time).epsilon(1e-8));
  for (int k = 0; k < 2; ++k) {
    CHECK(g.device[k].valid == 1);
    for (int i = 0; i < 3; ++i) CHECK(g.device[k].position[i] == Approx(f.device[k].position[i]).epsilon(1e-8));
    for (int i = 0; i < 4; ++i) CHECK(g.device[k].rotation[i] == Approx(f.device[k].rotation[i]).margin(1e-8));
    for (int i = 0; i < 3; ++i) CHECK(g.device[k].acceleration[i] == Approx(f.device[k].acceleration[i]).margin(1e-7));
  }
  CHECK(g.device[2].valid == 0);
  CHECK_FALSE(runtime::parse_tracker_csv(runtime::tracker_csv_header(), g, &err));
  CHECK(err.empty());  // a header, not an error
  CHECK_FALSE(runtime::parse_tracker_csv("0.1,2,3", g, &err));
  CHECK_THAT(err, Catch::Contains("3 columns, expected 31"));
  std::string bad = runtime::format_tracker_csv(frames[0]);
  bad.replace(bad.find(','), 1, ",x");
  CHECK_FALSE(runtime::parse_tracker_csv(bad, g, &err));
  CHECK_THAT(err, Catch::Contains("column 2"));
  // One NaN cell: the device counts as present, and the tracker holds it as unusable.
  std::string one = runtime::format_tracker_csv(frames[0]);
  one.replace(one.find(',') + 1, one.find(',', one.find(',') + 1) - one.find(',') - 1, "nan");
  REQUIRE(runtime::parse_tracker_csv(one, g, &err));
  CHECK(g.device[0].valid == 1);
  CHECK(std::isnan(g.device[0].position[0]));
}

TEST_CASE("motion io: pose CSV has one column per header name", "[runtime][io]") {
  const runtime::PoseSequence seq = predicted(3);
  const std::string h = runtime::pose_csv_header(), r = runtime::format_pose_csv(seq.poses[2]);
  const auto count = [](const std::string& s) { return std::count(s.begin(), s.end(), ',') + 1; };
  CHECK(count(h) == 3 + 23 * 7 + 2);
  CHECK(count(r) == count(h));
  CHECK_THAT(h, Catch::StartsWith("time,status,ticks,Pelvis_px"));
}

TEST_CASE("motion io: BVH export parses back with its joints, frames and motion", "[runtime][io]") {
  const runtime::PoseSequence seq = predicted(90);
  const std::string path = tmp("motion.bvh");
  runtime::write_bvh(path, seq);
  const Bvh b = read_bvh_small(path);
  CHECK(b.joints.size() == 23);
  CHECK(b.joints == data::bvh_joint_names());
  CHECK(b.channels == 6 + 22 * 3);
  CHECK(b.frames == 90);
  CHECK(b.frame_time == Approx(1.0 / 60.0));
  REQUIRE(b.motion.size() == 90);
  for (const auto& row : b.motion) REQUIRE(row.size() == size_t(b.channels));
  // Our importer rebuilds the same world poses (cm with 5 decimals, angles to 1e-5 deg).
  const data::Clip c = data::import_bvh(path);
  REQUIRE(c.frames == 90);
  double dp = 0, dq = 0;
  for (int64_t t = 0; t < c.frames; ++t)
    for (int j = 0; j < 23; ++j) {
      const JointTransform& w = seq.poses[size_t(t)].joint[j];
      for (int k = 0; k < 3; ++k) dp = std::max(dp, std::abs(c.pos(t, j)[k] - w.position[k]));
      const model::Mat3 R = model::quat_to_matrix(model::Quat(w.rotation[0], w.rotation[1], w.rotation[2], w.rotation[3]));
      dq = std::max(dq, (c.rot(t, j) - R).cwiseAbs().maxCoeff());
    }
  INFO("max |dp| " << dp << " m, max |dR| " << dq);
  CHECK(dp < 1e-4);
  CHECK(dq < 1e-5);
  for (int j = 1; j < 23; ++j)
    for (int k = 0; k < 3; ++k) CHECK(c.offsets(j, k) == Approx(seq.skeleton(j, k)).margin(1e-7));
}

TEST_CASE("motion io: the predicted motion as a clip passes validation and reads back", "[runtime][io]") {
  const runtime::PoseSequence seq = predicted(40);
  const data::Clip c = runtime::clip_from_poses(seq, "pred");
  const std::string path = tmp("pred.h5");
  data::write_clip(path, c);
  const data::Clip r = data::read_clip(path);
  CHECK(r.frames == 40);
  CHECK(r.fps == 60.0);
  CHECK(r.acc_derived);
  CHECK(r.contacts_derived);
  for (int j = 0; j < 23; ++j)
    for (int k = 0; k < 3; ++k) CHECK(r.pos(39, j)[k] == Approx(seq.poses[39].joint[j].position[k]).margin(1e-6));
  CHECK_THROWS_WITH(runtime::clip_from_poses({}, "x"), Catch::Contains("no poses"));
}
