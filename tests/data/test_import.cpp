// MVNX (v3, v4) and BVH import: round trips through small writers, missing channels,
// malformed files, partial configurations (issue 3 §3).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "data/import.h"
#include "data/synth.h"
#include "nn/error.h"
#include "support/mvnx_writer.h"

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

using diva::test::MvnxWriteOptions;

// The support writer's file in this test's folder.
std::string mvnx_file(const Clip& c, const std::string& name, const MvnxWriteOptions& o) {
  return diva::test::write_mvnx(c, tmp_path(name), o);
}

double max_diff(const std::vector<double>& a, const std::vector<double>& b) {
  REQUIRE(a.size() == b.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

// A small BVH writer in the Xsens naming: ZXY Euler angles in degrees, cm.
std::string write_bvh(const Clip& c, const std::string& name) {
  const std::string path = tmp_path(name);
  std::ofstream f(path);
  f.precision(10);
  const auto& names = bvh_joint_names();
  std::vector<int> order;  // depth-first, the order of the MOTION columns
  std::function<void(int, int)> joint = [&](int j, int depth) {
    const std::string ind(size_t(depth) * 2, ' ');
    order.push_back(j);
    f << ind << (j == 0 ? "ROOT " : "JOINT ") << names[size_t(j)] << "\n" << ind << "{\n";
    const Vec3 o = j == 0 ? Vec3::Zero() : Vec3(c.offsets.row(j).transpose() * 100.0);
    f << ind << "  OFFSET " << o.x() << ' ' << o.y() << ' ' << o.z() << "\n";
    f << ind << "  CHANNELS " << (j == 0 ? "6 Xposition Yposition Zposition " : "3 ") << "Zrotation Xrotation Yrotation\n";
    bool leaf = true;
    for (int k = 0; k < kNumSegments; ++k)
      if (segment_parents()[k] == j) joint(k, depth + 1), leaf = false;
    if (leaf) f << ind << "  End Site\n" << ind << "  {\n" << ind << "    OFFSET 0 0 5\n" << ind << "  }\n";
    f << ind << "}\n";
  };
  f << "HIERARCHY\n";
  joint(0, 0);
  f << "MOTION\nFrames: " << c.frames << "\nFrame Time: " << 1.0 / c.fps << "\n";
  for (int64_t t = 0; t < c.frames; ++t) {
    Rotations G;
    for (int j = 0; j < kNumSegments; ++j) G[j] = c.rot(t, j);
    const Rotations L = global_to_local(G);
    const Vec3 root = c.pos(t, 0) * 100.0;
    f << root.x() << ' ' << root.y() << ' ' << root.z();
    for (int j : order) {
      const Vec3 e = L[j].eulerAngles(2, 0, 1) * (180.0 / 3.14159265358979323846);
      f << ' ' << e[0] << ' ' << e[1] << ' ' << e[2];
    }
    f << "\n";
  }
  return path;
}

}  // namespace

TEST_CASE("mvnx: v4 round trip matches the source to 1e-5", "[import]") {
  const Clip& c = source_clip();
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "v4.mvnx", {}), {}, &rep);
  CHECK(r.source == "mvnx");
  CHECK(r.frames == c.frames);
  CHECK(r.fps == c.fps);
  CHECK(r.subject_id == c.subject_id);
  CHECK(max_diff(r.positions, c.positions) < 1e-5);
  CHECK(max_diff(r.orientations, c.orientations) < 1e-5);
  CHECK(max_diff(r.free_acc, c.free_acc) < 1e-5);
  CHECK(r.heel_toe == c.heel_toe);
  CHECK(r.contacts == c.contacts);
  CHECK(!r.acc_derived);
  CHECK(!r.contacts_derived);
  CHECK((r.offsets - c.offsets).cwiseAbs().maxCoeff() < 1e-5);
  CHECK(!rep.notes.empty());  // the skipped MVN calibration frames are reported
}

TEST_CASE("mvnx: v3 without contacts derives and flags them", "[import]") {
  const Clip& c = source_clip();
  MvnxWriteOptions o;
  o.version = 3, o.contacts = false;
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "v3.mvnx", o), {}, &rep);
  CHECK(max_diff(r.positions, c.positions) < 1e-5);
  CHECK(max_diff(r.orientations, c.orientations) < 1e-5);
  CHECK(max_diff(r.free_acc, c.free_acc) < 1e-5);
  CHECK(r.contacts_derived);
  bool noted = false;
  for (const auto& n : rep.notes) noted = noted || n.find("contacts derived") != std::string::npos;
  CHECK(noted);
  // Derived contacts agree with the generator's labels on most frames.
  int64_t agree = 0;
  for (size_t i = 0; i < c.contacts.size(); ++i) agree += r.contacts[i] == c.contacts[i];
  CHECK(double(agree) / double(c.contacts.size()) > 0.8);
}

TEST_CASE("mvnx: missing free acceleration is derived from positions", "[import]") {
  const Clip& c = source_clip();
  MvnxWriteOptions o;
  o.acc = false;
  ImportReport rep;
  const Clip r = import_mvnx(mvnx_file(c, "noacc.mvnx", o), {}, &rep);
  CHECK(r.acc_derived);
  // Central second differences of the head position.
  const int s = r.sensor_index("Head");
  const int64_t t = 50;
  const Vec3 d2 = (c.pos(t + 1, Head) - 2 * c.pos(t, Head) + c.pos(t - 1, Head)) * c.fps * c.fps;
  CHECK((r.acc(t, s) - d2).norm() < 1e-3);
}

TEST_CASE("mvnx: decimation to a lower rate", "[import]") {
  const Clip& c = source_clip();
  ImportOptions io;
  io.target_fps = 30;
  const Clip r = import_mvnx(mvnx_file(c, "deci.mvnx", {}), io);
  CHECK(r.fps == 30);
  CHECK(r.frames == (c.frames + 1) / 2);
  CHECK((r.pos(10, Head) - c.pos(20, Head)).norm() < 1e-6);
  io.target_fps = 25;
  CHECK_THROWS_WITH(import_mvnx(mvnx_file(c, "deci2.mvnx", {}), io), Catch::Contains("integer"));
}

TEST_CASE("mvnx: malformed and incomplete files are clear errors", "[import]") {
  const Clip& c = source_clip();
  const std::string good = mvnx_file(c, "good.mvnx", {});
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
  MvnxWriteOptions o;
  o.drop_segment = RightToe;
  CHECK_THROWS_WITH(import_mvnx(mvnx_file(c, "22seg.mvnx", o)), Catch::Contains("23"));
  MvnxWriteOptions v;
  v.version = 2;
  CHECK_THROWS_WITH(import_mvnx(mvnx_file(c, "v2.mvnx", v)), Catch::Contains("version"));
  // Integers past int and rates past reason are errors, not undefined conversions.
  v.version = 4;
  {
    std::ifstream in2(mvnx_file(c, "big.mvnx", v));
    std::stringstream s2;
    s2 << in2.rdbuf();
    for (const auto& [from, to] : {std::pair<std::string, std::string>{"mvnx version=\"4\"", "mvnx version=\"99999999999999\""},
                                   {"frameRate=\"60\"", "frameRate=\"1e999\""}}) {
      std::string text = s2.str();
      REQUIRE(text.find(from) != std::string::npos);
      text.replace(text.find(from), from.size(), to);
      const std::string t = tmp_path("big_edit.mvnx");
      std::ofstream(t) << text;
      INFO(to);
      CHECK_THROWS_AS(import_mvnx(t), diva::Error);
    }
  }
  CHECK_THROWS_AS(import_mvnx(tmp_path("missing.mvnx")), diva::Error);
}

TEST_CASE("mvnx: partial configurations need --allow-partial", "[import]") {
  MvnxWriteOptions o;
  o.configuration = "UpperBody";
  const std::string p = mvnx_file(source_clip(), "upper.mvnx", o);
  CHECK_THROWS_WITH(import_mvnx(p), Catch::Contains("allow-partial"));
  ImportOptions io;
  io.allow_partial = true;
  CHECK_NOTHROW(import_mvnx(p, io));
}

TEST_CASE("bvh: round trip matches the source to 1e-5", "[import]") {
  const Clip& c = source_clip();
  ImportReport rep;
  const Clip r = import_bvh(write_bvh(c, "clip.bvh"), {}, &rep);
  CHECK(r.source == "bvh");
  CHECK(r.frames == c.frames);
  CHECK(r.fps == Approx(c.fps));
  CHECK(max_diff(r.positions, c.positions) < 1e-5);
  CHECK(max_diff(r.orientations, c.orientations) < 1e-5);
  CHECK((r.offsets - c.offsets).cwiseAbs().maxCoeff() < 1e-7);
  CHECK(r.acc_derived);
  CHECK(r.contacts_derived);
  CHECK(rep.notes.size() == 2);
}

TEST_CASE("bvh: wrong names, hierarchy and numbers are errors", "[import]") {
  const Clip& c = source_clip();
  const std::string good = write_bvh(c, "good.bvh");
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
  {
    const std::string p = tmp_path("short.bvh");
    std::ofstream(p) << text.substr(0, text.size() - 200);
    CHECK_THROWS_WITH(import_bvh(p), Catch::Contains("end of file"));
  }
  CHECK_THROWS_AS(import_file(tmp_path("clip.fbx")), diva::Error);
}
