// The HDF5 layer: exact round trips, shape checks, and clear errors on bad files.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "nn/hdf5.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva;

namespace {
std::string tmp_path(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / "diva_tests";
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}
}  // namespace

TEST_CASE("hdf5: datasets, strings and attributes round trip exactly", "[hdf5]") {
  const std::string p = tmp_path("rt.h5");
  std::vector<float> f = {1.5f, -2.25f, 3.0f, 1e-30f, 7.f, 8.f};
  std::vector<double> d = {0.1, 0.2, 0.3};
  std::vector<int64_t> i = {1, -2, 3};
  {
    h5::File file = h5::File::create(p);
    file.write("a/b/floats", f.data(), {2, 3});
    file.write("doubles", d.data(), {3});
    file.write("ints", i.data(), {3});
    file.write_strings("names", {"Pelvis", "L5", ""});
    file.set_attr("/", "format", std::string("diva-test"));
    file.set_attr("/", "version", int64_t(3));
    file.set_attr("a/b/floats", "scale", 0.5);
    file.set_attr("/", "state", std::vector<int64_t>{1, 2, 3, 4});
  }
  h5::File file = h5::File::open(p);
  h5::Dims got;
  CHECK(file.read<float>("a/b/floats", {2, 3}, &got) == f);
  CHECK(got == h5::Dims{2, 3});
  CHECK(file.read<double>("doubles") == d);
  CHECK(file.read<int64_t>("ints") == i);
  CHECK(file.read_strings("names") == std::vector<std::string>{"Pelvis", "L5", ""});
  CHECK(file.attr_string("/", "format") == "diva-test");
  CHECK(file.attr_int("/", "version") == 3);
  CHECK(file.attr_double("a/b/floats", "scale") == 0.5);
  CHECK(file.attr_ints("/", "state") == std::vector<int64_t>{1, 2, 3, 4});
  CHECK(file.datasets() == std::vector<std::string>{"a/b/floats", "doubles", "ints", "names"});
  CHECK(file.datasets("a") == std::vector<std::string>{"b/floats"});
  CHECK(file.exists("a/b"));
  CHECK(!file.exists("a/x/y"));
}

TEST_CASE("hdf5: wrong shapes, missing names and bad files are clear errors", "[hdf5]") {
  const std::string p = tmp_path("bad.h5");
  {
    h5::File file = h5::File::create(p);
    std::vector<float> f(6, 1.f);
    file.write("x", f.data(), {2, 3});
  }
  h5::File file = h5::File::open(p);
  std::string m = error_of([&] { file.read<float>("x", {3, 2}); });
  CHECK(m.find("x") != std::string::npos);
  CHECK(m.find("(2, 3)") != std::string::npos);
  CHECK(m.find("(3, 2)") != std::string::npos);
  CHECK(error_of([&] { file.read<float>("nope"); }).find("missing dataset nope") != std::string::npos);
  CHECK(error_of([&] { file.attr_int("/", "k"); }).find("missing attribute k") != std::string::npos);
  CHECK(file.read<float>("x", {-1, 3}).size() == 6);

  // A text file, a missing file and a truncated file.
  const std::string txt = tmp_path("text.h5");
  std::ofstream(txt) << "hello, not hdf5";
  CHECK(error_of([&] { h5::File::open(txt); }).find("not an HDF5 file") != std::string::npos);
  CHECK(error_of([&] { h5::File::open(tmp_path("missing.h5")); }).find("no such file") != std::string::npos);
  const std::string cut = tmp_path("cut.h5");
  {
    h5::File big = h5::File::create(cut);
    std::vector<double> v(100000, 2.0);
    big.write("big", v.data(), {100000});
  }
  std::filesystem::resize_file(cut, std::filesystem::file_size(cut) / 2);
  const std::string e = error_of([&] {
    h5::File t = h5::File::open(cut);
    t.read<double>("big");
  });
  CHECK(!e.empty());
  CHECK(e.find(cut) != std::string::npos);
}

TEST_CASE("hdf5: atomic write leaves the old file when the writer fails", "[hdf5]") {
  const std::string p = tmp_path("atomic.h5");
  h5::write_atomically(p, [](h5::File& f) { f.set_attr("/", "v", int64_t(1)); });
  CHECK_THROWS_AS(h5::write_atomically(p, [](h5::File& f) {
                    f.set_attr("/", "v", int64_t(2));
                    throw Error("writer failed");
                  }),
                  Error);
  CHECK(h5::File::open(p).attr_int("/", "v") == 1);
  CHECK(!std::filesystem::exists(p + ".tmp." + std::to_string(::getpid())));
}
