// h5::File::open_image: a file held in memory reads as the file does; junk is an error.
#include <catch2/catch.hpp>

#include <fstream>
#include <iterator>

#include "nn/hdf5.h"

using namespace diva;

TEST_CASE("hdf5: an in-memory image reads like the file it was copied from", "[runtime][hdf5]") {
  const std::string path = std::string(DIVA_BINARY_DIR) + "/test_runtime_image.h5";
  const std::vector<float> w = {1.5f, -2.0f, 3.25f, 0.0f, 7.0f, -1e-3f};
  {
    h5::File f = h5::File::create(path);
    f.write("model/layer/weight", w.data(), {2, 3});
    f.set_attr("/", "note", std::string("hello"));
    f.set_attr("/", "step", int64_t(42));
  }
  std::vector<char> bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  REQUIRE(bytes.size() > 8);
  h5::File img = h5::File::open_image(bytes.data(), bytes.size(), "image of test file");
  bytes.assign(bytes.size(), 0);  // the image was copied: the caller's buffer may go
  CHECK(img.path() == "image of test file");
  h5::Dims got;
  CHECK(img.read<float>("model/layer/weight", {2, 3}, &got) == w);
  CHECK(img.attr_string("/", "note") == "hello");
  CHECK(img.attr_int("/", "step") == 42);
  CHECK(img.datasets("/") == std::vector<std::string>{"model/layer/weight"});
  CHECK_THROWS_WITH(img.read<float>("model/missing"), Catch::Contains("image of test file"));
}

TEST_CASE("hdf5: images that are not HDF5, or cut short, are clear errors", "[runtime][hdf5]") {
  const char junk[] = "not an hdf5 file at all";
  CHECK_THROWS_WITH(h5::File::open_image(junk, sizeof junk, "junk"), Catch::Contains("junk: not an HDF5 file image"));
  CHECK_THROWS_WITH(h5::File::open_image(nullptr, 0, "null"), Catch::Contains("not an HDF5 file image"));
  const std::string path = std::string(DIVA_BINARY_DIR) + "/test_runtime_image2.h5";
  {
    h5::File f = h5::File::create(path);
    std::vector<double> big(4096, 1.0);
    f.write("x", big.data(), {4096});
  }
  std::ifstream in(path, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // The signature survives, the rest is cut off: opening or reading fails with the name.
  CHECK_THROWS_WITH(
      [&] {
        h5::File f = h5::File::open_image(bytes.data(), 200, "truncated");
        f.read<double>("x");
      }(),
      Catch::Contains("truncated"));
}
