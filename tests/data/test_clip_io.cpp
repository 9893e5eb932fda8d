// The clip file: round trip, and every kind of bad file gives a diva::Error, never a crash
// (issue 3 §1).
#include <catch2/catch.hpp>

#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "data/clip.h"
#include "data/synth.h"
#include "nn/error.h"
#include "nn/hdf5.h"
#include "support/helpers.h"

using namespace diva::data;
namespace fs = std::filesystem;

namespace {

std::string tmp_path(const std::string& name) {
  const fs::path d = fs::path(DIVA_BINARY_DIR) / "test_tmp" / "clip_io";
  fs::create_directories(d);
  return (d / name).string();
}

const Clip& small_clip() {
  static const Clip c = [] {
    diva::nn::Rng rng(4);
    GenClipOptions opt;
    opt.seconds = 3;
    return generate_clip(sample_subject("s01", rng), {Category::Walk}, 3, opt, "small");
  }();
  return c;
}

// Writes a clip like write_clip, but lets one dataset be replaced (wrong shape, values),
// and writes the body convention given (-1: none, as clips before issue 13).
void write_tampered(const std::string& path, const Clip& c, const std::string& replace,
                    const std::vector<float>& values, const diva::h5::Dims& dims,
                    int64_t convention = diva::model::kBodyConvention) {
  diva::h5::File f = diva::h5::File::create(path);
  if (convention >= 0) f.set_attr("/", "body_convention", convention);
  const int64_t T = c.frames, J = 23, S = int64_t(c.sensors.size());
  f.set_attr("/", "format", std::string(kClipFormatName));
  f.set_attr("/", "format_version", kClipFormatVersion);
  f.set_attr("/", "name", c.name);
  f.set_attr("/", "source", c.source);
  f.set_attr("/", "fps", c.fps);
  f.set_attr("/", "frames", T);
  f.set_attr("/", "subject_id", c.subject_id);
  f.set_attr("/", "subject_height_m", c.subject_height);
  std::vector<std::string> names(diva::model::segment_names().begin(), diva::model::segment_names().end());
  std::vector<int32_t> parents(diva::model::segment_parents().begin(), diva::model::segment_parents().end());
  f.write_strings("skeleton/segment_names", names);
  f.write("skeleton/parents", parents.data(), {J});
  f.write("skeleton/offsets", c.offsets.data(), {J, 3});
  auto put = [&](const std::string& name, const std::vector<double>& v, const diva::h5::Dims& d) {
    if (name == replace) return f.write(name, values.data(), dims);
    std::vector<float> x(v.begin(), v.end());
    f.write(name, x.data(), d);
  };
  put("motion/positions", c.positions, {T, J, 3});
  put("motion/orientations", c.orientations, {T, J, 4});
  f.write_strings("imu/sensor_names", c.sensors);
  put("imu/free_acceleration", c.free_acc, {T, S, 3});
  f.write("contacts/feet", c.contacts.data(), {T, 2});
  f.write("labels/category", c.category.data(), {T});
  f.write_strings("labels/category_names", c.category_names);
}

}  // namespace

TEST_CASE("clip io: write then read gives the clip back", "[clip]") {
  const Clip& c = small_clip();
  const std::string p = tmp_path("roundtrip.h5");
  write_clip(p, c);
  const Clip r = read_clip(p);
  CHECK(r.frames == c.frames);
  CHECK(r.fps == c.fps);
  CHECK(r.subject_id == c.subject_id);
  CHECK(r.sensors == c.sensors);
  CHECK(r.contacts == c.contacts);
  CHECK(r.heel_toe == c.heel_toe);
  CHECK(r.category == c.category);
  CHECK(r.category_names == c.category_names);
  CHECK((r.offsets - c.offsets).norm() == 0);  // float64 on disk
  double err = 0;
  for (size_t i = 0; i < c.positions.size(); ++i) err = std::max(err, std::abs(r.positions[i] - c.positions[i]));
  for (size_t i = 0; i < c.free_acc.size(); ++i) err = std::max(err, std::abs(r.free_acc[i] - c.free_acc[i]) / 100);
  CHECK(err < 1e-5);  // float32 storage
  CHECK(r.has_calibration());
  // Version 2: checksummed metadata, names as fixed-length strings (no global heap).
  CHECK(diva::h5::File::open(p).superblock_version() == 2);
  CHECK(diva::h5::File::open(p).attr_int("/", "format_version") == 2);
  const hid_t fid = H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  for (const char* name : {"/skeleton/segment_names", "/imu/sensor_names", "/labels/category_names", "/calibration/pose_names"}) {
    const hid_t ds = H5Dopen2(fid, name, H5P_DEFAULT);
    const hid_t type = H5Dget_type(ds);
    INFO(name);
    CHECK(H5Tget_class(type) == H5T_STRING);
    CHECK(H5Tis_variable_str(type) == 0);
    H5Tclose(type);
    H5Dclose(ds);
  }
  H5Fclose(fid);
}

TEST_CASE("clip io: missing, truncated and corrupted files are errors", "[clip]") {
  const std::string p = tmp_path("good.h5");
  write_clip(p, small_clip());
  CHECK_THROWS_AS(read_clip(tmp_path("does_not_exist.h5")), diva::Error);
  const auto size = fs::file_size(p);
  for (double frac : {0.0, 0.01, 0.3, 0.6, 0.95}) {
    const std::string t = tmp_path("truncated.h5");
    fs::copy_file(p, t, fs::copy_options::overwrite_existing);
    fs::resize_file(t, uintmax_t(double(size) * frac));
    INFO("truncated to " << frac);
    CHECK_THROWS_AS(read_clip(t), diva::Error);
  }
  {  // garbage over the superblock
    const std::string t = tmp_path("header.h5");
    fs::copy_file(p, t, fs::copy_options::overwrite_existing);
    std::fstream f(t, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(0);
    const std::string junk(64, 'x');
    f.write(junk.data(), std::streamsize(junk.size()));
    f.close();
    CHECK_THROWS_AS(read_clip(t), diva::Error);
  }
  {  // 0xFF bytes over the raw orientation data: NaNs, caught by validation
    haddr_t offset;
    {
      hid_t fid = H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
      hid_t ds = H5Dopen2(fid, "/motion/orientations", H5P_DEFAULT);
      offset = H5Dget_offset(ds);
      H5Dclose(ds);
      H5Fclose(fid);
    }
    REQUIRE(offset != HADDR_UNDEF);
    const std::string t = tmp_path("data.h5");
    fs::copy_file(p, t, fs::copy_options::overwrite_existing);
    std::fstream f(t, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(std::streamoff(offset + 400));
    const std::string junk(256, char(0xFF));
    f.write(junk.data(), std::streamsize(junk.size()));
    f.close();
    CHECK_THROWS_WITH(read_clip(t), Catch::Contains("orientations"));
  }
  {  // not an HDF5 file at all
    const std::string t = tmp_path("text.h5");
    std::ofstream(t) << "hello";
    CHECK_THROWS_AS(read_clip(t), diva::Error);
  }
}

TEST_CASE("clip io: wrong shapes and invalid values name the dataset", "[clip]") {
  const Clip& c = small_clip();
  const int64_t T = c.frames;
  const std::string t = tmp_path("tampered.h5");
  {
    write_tampered(t, c, "motion/positions", std::vector<float>(size_t(T) * 22 * 3, 0.f), {T, 22, 3});
    CHECK_THROWS_WITH(read_clip(t), Catch::Contains("motion/positions"));
  }
  {
    write_tampered(t, c, "motion/orientations", std::vector<float>(size_t(T - 1) * 23 * 4, 0.f), {T - 1, 23, 4});
    CHECK_THROWS_WITH(read_clip(t), Catch::Contains("motion/orientations"));
  }
  {
    std::vector<float> q(c.orientations.begin(), c.orientations.end());
    q[4 * 5] = 0.5f;  // frame 0, segment 5: not unit length
    write_tampered(t, c, "motion/orientations", q, {T, 23, 4});
    CHECK_THROWS_WITH(read_clip(t), Catch::Contains("unit length"));
  }
  {
    std::vector<float> p(c.positions.begin(), c.positions.end());
    p[10] = std::nanf("");
    write_tampered(t, c, "motion/positions", p, {T, 23, 3});
    CHECK_THROWS_WITH(read_clip(t), Catch::Contains("NaN"));
  }
  {
    write_tampered(t, c, "imu/free_acceleration", std::vector<float>(size_t(T) * 3 * 2, 0.f), {T, 3, 2});
    CHECK_THROWS_WITH(read_clip(t), Catch::Contains("imu/free_acceleration"));
  }
  {  // a frame count past the data: refused by shape before anything the size of it is allocated
    write_tampered(t, c, "", {}, {});
    const hid_t fid = H5Fopen(t.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t a = H5Aopen(fid, "frames", H5P_DEFAULT);
    const int64_t huge = kMaxClipFrames;
    H5Awrite(a, H5T_NATIVE_INT64, &huge);
    H5Aclose(a);
    H5Fclose(fid);
    CHECK_THROWS_WITH(read_clip(t), Catch::Contains("expected (268435456, 23, 3)"));
  }
}

// Issue 13: clips record the body convention; older ones are refused with a message, or
// migrated on request, and the migration of a generated clip is exact.
TEST_CASE("clip io: clips of the old body convention are refused, or migrated exactly", "[clip]") {
  using namespace diva::model;
  const Clip& c = small_clip();
  // The same motion in convention 1's frames: arms down at identity, R_old = R_v4 C_j,
  // arm offsets C_parent^T o.
  Clip old = c;
  for (int j = 1; j < kNumSegments; ++j)
    old.offsets.row(j) = (mvn_v3_frame(segment_parents()[size_t(j)]).transpose() * c.offsets.row(j).transpose()).transpose();
  for (int64_t t = 0; t < c.frames; ++t)
    for (int j = 0; j < kNumSegments; ++j) old.set_quat(t, j, matrix_to_quat(Mat3(c.rot(t, j) * mvn_v3_frame(j))));
  CHECK_THROWS_WITH(validate_clip(old, "old"), Catch::Contains("degrees from its direction in the MVN v4 T-pose"));
  const std::string p = tmp_path("old.h5");
  write_tampered(p, old, "", {}, {}, -1);
  CHECK_THROWS_WITH(read_clip(p), Catch::Contains("written in body convention 1"));
  CHECK_THROWS_WITH(read_clip(p), Catch::Contains("divadata migrate"));
  ReadOptions ro;
  ro.migrate = true;
  const Clip m = read_clip(p, ro);
  CHECK((m.offsets - c.offsets).cwiseAbs().maxCoeff() < 1e-12);
  double worst = 0;
  for (int64_t t = 0; t < c.frames; ++t)
    for (int j = 0; j < kNumSegments; ++j) worst = std::max(worst, rotation_angle_between(m.rot(t, j), c.rot(t, j)));
  CHECK(worst < 1e-6);  // float storage
  // A clip converted from an MVN v4 file before the stamp existed is already in v4's frames.
  Clip v4 = c;
  CHECK(migrate_clip(v4, 1).find("only its convention stamp") != std::string::npos);
  CHECK(v4.orientations == c.orientations);
  // A clip that follows neither is refused.
  Clip odd = c;
  odd.offsets.row(RightForeArm) << 0, 0, 0.25;  // forward: neither down nor out
  CHECK_THROWS_WITH(migrate_clip(odd, 1), Catch::Contains("re-convert it"));
  // What write_clip writes is stamped with the current convention.
  write_clip(tmp_path("new.h5"), c);
  CHECK(diva::h5::File::open(tmp_path("new.h5")).attr_int("/", "body_convention") == kBodyConvention);
}

TEST_CASE("clip io: validation of in-memory clips", "[clip]") {
  Clip c = small_clip();
  CHECK_NOTHROW(validate_clip(c, "ok"));
  {
    Clip d = c;
    d.fps = 0;
    CHECK_THROWS_WITH(validate_clip(d, "x"), Catch::Contains("frame rate"));
  }
  {
    Clip d = c;
    d.sensors[0] = "Pelvis";  // Head missing now
    CHECK_THROWS_WITH(validate_clip(d, "x"), Catch::Contains("Head"));
  }
  {
    Clip d = c;
    d.offsets *= 100;  // centimetres
    CHECK_THROWS_WITH(validate_clip(d, "x"), Catch::Contains("metres"));
  }
  {
    Clip d = c;
    d.contacts[3] = 2;
    CHECK_THROWS_WITH(validate_clip(d, "x"), Catch::Contains("contacts"));
  }
  {
    Clip d = c;
    d.category[0] = 99;
    CHECK_THROWS_WITH(validate_clip(d, "x"), Catch::Contains("category"));
  }
  {
    Clip d = c;
    d.positions.pop_back();
    CHECK_THROWS_WITH(validate_clip(d, "x"), Catch::Contains("positions"));
  }
  // write_clip refuses an invalid clip and leaves no file behind.
  Clip d = c;
  d.fps = -1;
  const std::string p = tmp_path("refused.h5");
  fs::remove(p);
  CHECK_THROWS_AS(write_clip(p, d), diva::Error);
  CHECK(!fs::exists(p));
}

// Issue 18: version 1 stored names as variable-length strings, read through libhdf5's
// global heap, where fuzzed files crashed the library (divadata inspect exited 139), in
// the HDF5 1.6 format, whose unchecked metadata libhdf5 misreads when damaged. Such a file
// is refused before libhdf5 opens it; rewritten in the 1.8 format, by its version
// attribute, before any string is read.
TEST_CASE("clip io: a version-1 clip (1.6 format, variable-length strings) is refused, naming why", "[clip]") {
  const std::string v1 = std::string(DIVA_SOURCE_DIR) + "/fuzz/corpus/clip/v1_clip.h5";  // the v1 writer's output
  REQUIRE(fs::exists(v1));
  const std::string e = diva::test::error_of([&] { read_clip(v1); });
  CHECK(e.find(v1) != std::string::npos);
  CHECK(e.find("superblock version 0") != std::string::npos);
  CHECK(e.find("version-1 clip must be made again") != std::string::npos);
#ifdef DIVA_H5REPACK
  const std::string repacked = tmp_path("v1_clip_repacked.h5");
  fs::remove(repacked);
  REQUIRE(std::system((std::string(DIVA_H5REPACK) + " -L '" + v1 + "' '" + repacked + "'").c_str()) == 0);
  const std::string e2 = diva::test::error_of([&] { read_clip(repacked); });
  CHECK(e2.find("format version 1") != std::string::npos);
  CHECK(e2.find("variable-length strings") != std::string::npos);
#endif
}
