// MVNX (v3, v4) and BVH import: round trips through our writers (data/export.h), the v3
// segment frames, rigid skeletons, resampling, missing channels, malformed files, partial
// configurations (issues 3 and 13).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "data/export.h"
#include "data/import.h"
#include "data/synth.h"
#include "nn/error.h"

using namespace diva::data;
using namespace diva::model;
namespace fs = std::filesystem;

namespace {

std::string tmp_path(const std::string& name) {
  const fs::path d = fs::path(DIVA_BINARY_DIR) / "test_tmp" / "import";
  fs::create_directories(d);
  return (d / name).string();
}

const Clip& source_clip() {
  static const Clip c = [] {
    diva::nn::Rng rng(12);
    GenClipOptions opt;
    opt.seconds = 4;
    return generate_clip(sample_subject("s07", rng), {Category::Walk, Category::Kick}, 5, opt, "src");
  }();
  return c;
}

// The clip as an MVNX file (data::write_mvnx), then `edit` applied to its text: the
// variants of real exports the importer must take or refuse.
std::string mvnx_file(const Clip& c, const std::string& name, int version = 4,
                      const std::function<void(std::string&)>& edit = nullptr) {
  const std::string path = tmp_path(name);
  MvnxExportOptions o;
  o.version = version;
  write_mvnx(path, c, o);
  if (edit) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    std::string text = ss.str();
    edit(text);
    std::ofstream(path) << text;
  }
  return path;
}

void replace_first(std::string& s, const std::string& from, const std::string& to) {
  const size_t at = s.find(from);
  REQUIRE(at != std::string::npos);
  s.replace(at, from.size(), to);
}

double max_diff(const std::vector<double>& a, const std::vector<double>& b) {
  REQUIRE(a.size() == b.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

// Largest angle between the clips' orientations, radians (q and -q are the same rotation).
double max_angle(const Clip& a, const Clip& b) {
  REQUIRE(a.frames == b.frames);
  double m = 0;
  for (int64_t t = 0; t < a.frames; ++t)
    for (int j = 0; j < kNumSegments; ++j) m = std::max(m, rotation_angle_between(a.rot(t, j), b.rot(t, j)));
  return m;
}

std::string bvh_file(const Clip& c, const std::string& name) {
  const std::string path = tmp_path(name);
  write_bvh(path, c);
  return path;
}

bool noted(const ImportReport& r, const std::string& what) {
  for (const auto& n : r.notes)
    if (n.find(what) != std::string::npos) return true;
  return false;
}

}  // namespace

TEST_CASE("mvnx: generated clip -> MVNX v4 -> import equals the clip, forward kinematics within 1 mm", "[import]") {
  const Clip& c = source_clip();
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "v4.mvnx"), {}, &rep);
  CHECK(rep.mvnx_version == 4);
  CHECK(r.source == "mvnx");
  CHECK(r.frames == c.frames);
  CHECK(r.fps == c.fps);
  CHECK(r.subject_id == c.subject_id);
  CHECK(max_diff(r.positions, c.positions) < 1e-5);
  CHECK(max_angle(r, c) < 1e-5);
  CHECK(max_diff(r.free_acc, c.free_acc) < 1e-5);
  CHECK(r.heel_toe == c.heel_toe);
  CHECK(r.contacts == c.contacts);
  CHECK(!r.acc_derived);
  CHECK(!r.contacts_derived);
  CHECK(!r.partial_body);
  CHECK((r.offsets - c.offsets).cwiseAbs().maxCoeff() < 1e-5);
  // The importer's own check: FK from the orientations and bone offsets reproduces every
  // recorded position, and it says how closely.
  INFO("worst FK residual " << rep.rigid.max_residual * 1000 << " mm, bone length spread "
                            << rep.rigid.max_length_spread * 1000 << " mm");
  CHECK(rep.rigid.max_residual < 1e-3);
  CHECK(rep.rigid.max_length_spread < 1e-4);
  CHECK(noted(rep, "forward kinematics"));
  CHECK(noted(rep, "calibration frames"));  // the skipped MVN calibration frames are reported
}

TEST_CASE("mvnx: a v3-style file (v3 arm frames) imports to the orientations of its v4 twin", "[import]") {
  const Clip& c = source_clip();
  const std::string v3 = mvnx_file(c, "v3.mvnx", 3);
  {  // the file carries the v3 frames: RightUpperArm in its tpose frame is (0.707, -0.707, 0, 0)
    std::ifstream in(v3);
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string text = ss.str();
    const size_t at = text.find("<orientation>", text.find("type=\"tpose\""));
    std::istringstream q(text.substr(at + 13));
    std::vector<double> v(4 * kNumSegments);
    for (double& x : v) q >> x;
    CHECK(v[RightUpperArm * 4] == Approx(0.7071068).margin(1e-6));
    CHECK(v[RightUpperArm * 4 + 1] == Approx(-0.7071068).margin(1e-6));
    CHECK(std::abs(v[RightUpperArm * 4 + 2]) + std::abs(v[RightUpperArm * 4 + 3]) < 1e-6);
    CHECK(v[Pelvis * 4] == Approx(1.0));
  }
  ImportReport r3, r4;
  const Clip a = import_mvnx(v3, {}, &r3), b = import_mvnx(mvnx_file(c, "v3twin.mvnx", 4), {}, &r4);
  CHECK(r3.mvnx_version == 3);
  CHECK(noted(r3, "6 segment frames re-expressed"));
  CHECK(max_angle(a, b) < 1e-6);
  CHECK(max_angle(a, c) < 1e-5);
  CHECK(max_diff(a.positions, b.positions) < 1e-6);
  CHECK((a.offsets - b.offsets).cwiseAbs().maxCoeff() < 1e-6);
  CHECK(r3.rigid.max_residual < 1e-3);
  // Without its tpose frame a v3 file cannot be mapped: refused, not guessed.
  CHECK_THROWS_WITH(import_mvnx(mvnx_file(c, "v3-notpose.mvnx", 3, [](std::string& s) {
                      replace_first(s, "type=\"tpose\"", "type=\"npose\"");
                    })),
                    Catch::Contains("tpose"));
}

TEST_CASE("mvnx: a non-rigid recording gets one skeleton, re-solved positions and its largest deviation", "[import]") {
  Clip c = source_clip();
  // Stretch the right forearm by up to 3 cm over part of the clip, as fusion engines do.
  for (int64_t t = 40; t < 120; ++t) {
    const double s = 0.03 * std::sin(3.14159265358979 * double(t - 40) / 80.0);
    const Vec3 d = (c.pos(t, RightHand) - c.pos(t, RightForeArm)).normalized() * s;
    c.set_pos(t, RightHand, c.pos(t, RightHand) + d);
  }
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "stretch.mvnx"), {}, &rep);
  INFO("residual " << rep.rigid.max_residual << " m, spread " << rep.rigid.max_length_spread << " m");
  CHECK(rep.rigid.max_length_spread == Approx(0.03).margin(2e-4));
  CHECK(rep.rigid.spread_segment == RightHand);
  CHECK(rep.rigid.max_residual == Approx(0.03).margin(2e-4));
  CHECK(rep.rigid.residual_segment == RightHand);
  CHECK(fk_residual(r) < 1e-6);  // rigid now
  CHECK((r.offsets - source_clip().offsets).cwiseAbs().maxCoeff() < 1e-5);  // the median ignores the stretch
  CHECK(max_diff(r.positions, source_clip().positions) < 1e-5);
}

TEST_CASE("mvnx: without contacts they are derived and flagged", "[import]") {
  Clip c = source_clip();
  c.contacts_derived = true;  // the writer leaves out what was not measured
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "nocontacts.mvnx"), {}, &rep);
  CHECK(max_diff(r.positions, c.positions) < 1e-5);
  CHECK(max_diff(r.free_acc, c.free_acc) < 1e-5);
  CHECK(r.contacts_derived);
  CHECK(noted(rep, "contacts derived"));
  // Derived contacts agree with the generator's labels on most frames.
  int64_t agree = 0;
  for (size_t i = 0; i < c.contacts.size(); ++i) agree += r.contacts[i] == c.contacts[i];
  CHECK(double(agree) / double(c.contacts.size()) > 0.8);
}

TEST_CASE("mvnx: contacts follow the file's footContactDefinition order", "[import]") {
  const Clip& c = source_clip();
  // Definition indices 0..3 relabelled RightFoot_Heel, RightFoot_Toe, LeftFoot_Heel,
  // LeftFoot_Toe, and every frame's values permuted to match.
  const Clip r = import_mvnx(mvnx_file(c, "order.mvnx", 4, [](std::string& s) {
    for (int i = 0; i < 4; ++i)
      replace_first(s, "index=\"" + std::to_string(i) + "\" label=\"" + heel_toe_names()[size_t(i)] + "\"",
                    "index=\"" + std::to_string(i) + "\" label=\"X" + heel_toe_names()[size_t((i + 2) % 4)] + "\"");
    for (int i = 0; i < 4; ++i) replace_first(s, "label=\"X", "label=\"");
    for (size_t at = s.find("<footContacts>"); at != std::string::npos; at = s.find("<footContacts>", at + 1)) {
      std::istringstream in(s.substr(at + 14, 16));
      int v[4];
      for (int& x : v) in >> x;
      const std::string perm = std::to_string(v[2]) + " " + std::to_string(v[3]) + " " + std::to_string(v[0]) + " " +
                               std::to_string(v[1]);
      s.replace(at + 14, 7, perm);
    }
  }));
  CHECK(r.heel_toe == c.heel_toe);
  CHECK(r.contacts == c.contacts);
}

TEST_CASE("mvnx: missing free acceleration is derived from positions", "[import]") {
  Clip c = source_clip();
  c.acc_derived = true;  // the writer leaves out what was not measured
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "noacc.mvnx"), {}, &rep);
  CHECK(r.acc_derived);
  CHECK(noted(rep, "Savitzky-Golay"));
  // Exactly data::derive_free_acc on the imported positions: the generator's clean
  // positions carry no jitter, so the filter keeps its narrowest window (the plain
  // central second difference).
  const int s = r.sensor_index("Head");
  const int64_t t = 50;
  const Vec3 d2 = (c.pos(t + 1, Head) - 2 * c.pos(t, Head) + c.pos(t - 1, Head)) * c.fps * c.fps;
  CHECK((r.acc(t, s) - d2).norm() < 1e-3);
}

TEST_CASE("mvnx and bvh: --fps resamples to any rate", "[import]") {
  const Clip& c = source_clip();
  ImportOptions io;
  io.target_fps = 30;  // every other frame
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "deci.mvnx"), io, &rep);
  CHECK(r.fps == 30);
  CHECK(r.frames == (c.frames + 1) / 2);
  CHECK((r.pos(10, Head) - c.pos(20, Head)).norm() < 1e-6);
  CHECK(noted(rep, "resampled 60.000 Hz -> 30.000 Hz"));
  // The measured acceleration is the mean over each output interval (frames 19 and 20).
  const int s = r.sensor_index("Head");
  CHECK((r.acc(10, s) - 0.5 * (c.acc(19, c.sensor_index("Head")) + c.acc(20, c.sensor_index("Head")))).norm() < 1e-5);
  io.target_fps = 25;  // not a divisor: interpolated
  const Clip q = import_mvnx(mvnx_file(c, "deci2.mvnx"), io);
  CHECK(q.fps == 25);
  CHECK(q.frames == int64_t(std::floor(double(c.frames - 1) * 25.0 / 60.0)) + 1);
  CHECK((q.pos(5, Pelvis) - c.pos(12, Pelvis)).norm() < 1e-6);  // 5 / 25 s = 12 / 60 s
  io.target_fps = 120;
  const Clip b = import_bvh(bvh_file(c, "up.bvh"), io);  // BVH too (issue 13: --fps was ignored)
  CHECK(b.fps == Approx(120));
  CHECK(b.frames == 2 * c.frames - 1);
  CHECK((b.pos(40, RightHand) - c.pos(20, RightHand)).norm() < 1e-4);
}

TEST_CASE("mvnx: malformed and incomplete files are clear errors", "[import]") {
  const Clip& c = source_clip();
  const std::string good = mvnx_file(c, "good.mvnx");
  {  // cut in the middle of an element
    const std::string t = tmp_path("cut.mvnx");
    fs::copy_file(good, t, fs::copy_options::overwrite_existing);
    fs::resize_file(t, fs::file_size(good) / 2);
    CHECK_THROWS_WITH(import_mvnx(t), Catch::Contains("malformed XML"));
  }
  {  // mismatched tags
    const std::string t = tmp_path("tags.mvnx");
    std::ofstream(t) << "<?xml version=\"1.0\"?><mvnx version=\"4\"><subject frameRate=\"60\"></mvnx>";
    CHECK_THROWS_WITH(import_mvnx(t), Catch::Contains("malformed XML"));
  }
  {  // numbers that are not numbers
    std::ifstream in(good);
    std::stringstream ss;
    ss << in.rdbuf();
    std::string s = ss.str();
    const size_t at = s.find("<position>", s.find("type=\"normal\""));
    s.insert(at + 10, "abc ");
    const std::string t = tmp_path("nan.mvnx");
    std::ofstream(t) << s;
    CHECK_THROWS_WITH(import_mvnx(t), Catch::Contains("not a number"));
  }
  CHECK_THROWS_WITH(import_mvnx(mvnx_file(c, "22seg.mvnx", 4, [](std::string& s) {
                      const size_t a = s.find("<segment label=\"RightToe\"");
                      s.erase(a, s.find("</segment>", a) + 10 - a);
                    })),
                    Catch::Contains("23"));
  CHECK_THROWS_WITH(import_mvnx(mvnx_file(c, "v2.mvnx", 4, [](std::string& s) {
                      replace_first(s, "<mvnx version=\"4\"", "<mvnx version=\"2\"");
                    })),
                    Catch::Contains("version"));
  // Integers past int and rates past reason are errors, not undefined conversions (issue 18).
  for (const auto& [from, to] : {std::pair<std::string, std::string>{"<mvnx version=\"4\"", "<mvnx version=\"99999999999999\""},
                                 {"frameRate=\"60\"", "frameRate=\"1e999\""}}) {
    INFO(to);
    CHECK_THROWS_AS(import_mvnx(mvnx_file(c, "big.mvnx", 4, [&, from = from, to = to](std::string& s) { replace_first(s, from, to); })),
                    diva::Error);
  }
  CHECK_THROWS_AS(import_mvnx(tmp_path("missing.mvnx")), diva::Error);
}

TEST_CASE("mvnx: partial configurations need --allow-partial, and the clip records it", "[import]") {
  const std::string p = mvnx_file(source_clip(), "upper.mvnx", 4, [](std::string& s) {
    replace_first(s, "configuration=\"FullBody\"", "configuration=\"UpperBody\"");
  });
  CHECK_THROWS_WITH(import_mvnx(p), Catch::Contains("allow-partial"));
  ImportOptions io;
  io.allow_partial = true;
  ImportReport rep;
  const Clip c = import_mvnx(p, io, &rep);
  CHECK(c.partial_body);
  CHECK(noted(rep, "UpperBody"));
  const std::string h5 = tmp_path("upper.h5");
  write_clip(h5, c);
  CHECK(read_clip(h5).partial_body);  // it travels with the file
  CHECK(!import_mvnx(mvnx_file(source_clip(), "full.mvnx")).partial_body);
}

TEST_CASE("convert: an output that is the input is refused, the recording kept", "[import]") {
  const std::string p = mvnx_file(source_clip(), "keep.mvnx");
  const auto size = fs::file_size(p);
  CHECK_THROWS_WITH(convert_file(p, p), Catch::Contains("is the input"));
  CHECK_THROWS_WITH(convert_file(p, (fs::path(p).parent_path() / "." / "keep.mvnx").string()),
                    Catch::Contains("is the input"));
  CHECK(fs::file_size(p) == size);
  CHECK(import_mvnx(p).frames == source_clip().frames);  // still the MVNX it was
  const std::string out = tmp_path("keep.h5");
  CHECK(convert_file(p, out).frames == source_clip().frames);
  CHECK(read_clip(out).frames == source_clip().frames);
}

TEST_CASE("bvh: round trip matches the source to 1e-5", "[import]") {
  const Clip& c = source_clip();
  ImportReport rep;
  const Clip r = import_bvh(bvh_file(c, "clip.bvh"), {}, &rep);
  CHECK(r.source == "bvh");
  CHECK(r.frames == c.frames);
  CHECK(r.fps == Approx(c.fps));
  CHECK(max_diff(r.positions, c.positions) < 1e-5);
  CHECK(max_angle(r, c) < 1e-5);
  CHECK((r.offsets - c.offsets).cwiseAbs().maxCoeff() < 1e-7);
  CHECK(r.acc_derived);
  CHECK(r.contacts_derived);
  CHECK(rep.rigid.max_residual < 1e-6);
  CHECK(noted(rep, "no IMU data"));
}

TEST_CASE("bvh: a rest pose other than the T-pose is mapped onto the convention through its offsets", "[import]") {
  const Clip& c = source_clip();
  // The same motion with an arms-down rest pose (the offsets and frames of mvn_v3_frame),
  // as some BVH exports have.
  Clip down = c;
  for (int j = 1; j < kNumSegments; ++j)
    down.offsets.row(j) = (mvn_v3_frame(segment_parents()[size_t(j)]).transpose() * c.offsets.row(j).transpose()).transpose();
  for (int64_t t = 0; t < c.frames; ++t)
    for (int j = 0; j < kNumSegments; ++j) down.set_quat(t, j, matrix_to_quat(Mat3(c.rot(t, j) * mvn_v3_frame(j))));
  ImportReport rep;
  const Clip r = import_bvh(bvh_file(down, "armsdown.bvh"), {}, &rep);
  CHECK(noted(rep, "RightUpperArm, RightForeArm, RightHand"));
  CHECK(max_angle(r, c) < 1e-5);
  CHECK(max_diff(r.positions, c.positions) < 1e-5);
  CHECK((r.offsets - c.offsets).cwiseAbs().maxCoeff() < 1e-7);
  // A T-pose BVH (ours) is taken as it is.
  ImportReport plain;
  import_bvh(bvh_file(c, "tpose.bvh"), {}, &plain);
  CHECK(!noted(plain, "rest pose"));
}

TEST_CASE("mvnx: a file whose frames are not MVN v4's is refused, not silently taken", "[import]") {
  // The v3-style file with its version attribute changed to 4: its arm frames then
  // contradict its positions' bone directions, which the importer checks.
  const std::string p = mvnx_file(source_clip(), "v3as4.mvnx", 3, [](std::string& s) {
    replace_first(s, "<mvnx version=\"3\"", "<mvnx version=\"4\"");
  });
  CHECK_THROWS_WITH(import_mvnx(p), Catch::Contains("not in the body convention"));
}

TEST_CASE("bvh: wrong names, hierarchy and numbers are errors", "[import]") {
  const Clip& c = source_clip();
  const std::string good = bvh_file(c, "good.bvh");
  std::ifstream in(good);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  auto variant = [&](const std::string& from, const std::string& to, const std::string& name) {
    std::string s = text;
    const size_t at = s.find(from);
    REQUIRE(at != std::string::npos);
    s.replace(at, from.size(), to);
    const std::string p = tmp_path(name);
    std::ofstream(p) << s;
    return p;
  };
  CHECK_THROWS_WITH(import_bvh(variant("JOINT Chest2", "JOINT Spine2", "name.bvh")), Catch::Contains("Spine2"));
  CHECK_THROWS_WITH(import_bvh(variant("Frames: ", "Frames: x", "frames.bvh")), Catch::Contains("not a number"));
  // Found by fuzz_bvh (issue 18): a channel count beyond int was cast first (undefined
  // behaviour), checked after.
  CHECK_THROWS_WITH(import_bvh(variant("CHANNELS 3", "CHANNELS 3016670000", "channels.bvh")),
                    Catch::Contains("3.01667e+09 channels, expected 0..6"));
  CHECK_THROWS_WITH(import_bvh(variant("CHANNELS 3", "CHANNELS 2.5", "channels2.bvh")), Catch::Contains("channels"));
  // Found by fuzz_bvh (this session's 10^6-execution run): a joint with two CHANNELS lines
  // read its frame values past the end of the row (ASan: heap-buffer-overflow).
  CHECK_THROWS_WITH(import_bvh(variant("CHANNELS 3", "CHANNELS 1 Xrotation\n    CHANNELS 3", "channels3.bvh")),
                    Catch::Contains("a second CHANNELS line, expected one"));
  {
    const std::string p = tmp_path("short.bvh");
    std::ofstream(p) << text.substr(0, text.rfind(' ', text.size() - 200));  // ends between two numbers
    CHECK_THROWS_WITH(import_bvh(p), Catch::Contains("end of file"));
  }
  CHECK_THROWS_AS(import_file(tmp_path("clip.fbx")), diva::Error);
}
