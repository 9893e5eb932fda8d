// The files fuzzing found that reach bad paths inside libhdf5 (fuzz/known/, listed in
// fuzz/README.md): every reader refuses each with a diva::Error, and none crashes. Where
// the bad path can be avoided, the error comes from our checks before libhdf5 gets there
// (the file's comment line in fuzz/known/README.md says which).
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "data/clip.h"
#include "model/model_file.h"
#include "nn/checkpoint.h"
#include "nn/error.h"
#include "nn/layers.h"
#include "runtime/tracker.h"

using namespace diva;

TEST_CASE("known files: every fuzzing reproducer is refused by every reader, without a crash", "[hdf5][fuzz]") {
  const std::filesystem::path dir = std::filesystem::path(DIVA_SOURCE_DIR) / "fuzz" / "known";
  REQUIRE(std::filesystem::is_directory(dir));
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    if (e.path().extension() != ".h5") continue;
    ++files;
    const std::string p = e.path().string();
    INFO(p);
    std::ifstream in(p, std::ios::binary);
    const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    CHECK_THROWS_AS(data::read_clip(p), Error);
    CHECK_THROWS_AS(model::load_fmodel(p), Error);
    CHECK_THROWS_AS(model::load_calib(p), Error);
    CHECK_THROWS_AS(Tracker::from_memory(bytes.data(), bytes.size()), Error);
    nn::Rng rng(1);
    nn::LinearOptions lo;
    lo.in = 3, lo.out = 2;
    nn::Linear lin(lo, rng);
    CHECK_THROWS_AS(nn::load_checkpoint(p, lin), Error);
  }
  CHECK(files > 0);
}

// Those refused before libhdf5 opens them (fuzz/known/README.md, last column "yes"): the
// message is our own check of the superblock, from every reader.
TEST_CASE("known files: the 1.6-format reproducer is refused before libhdf5 opens it", "[hdf5][fuzz]") {
  const std::string p = std::string(DIVA_SOURCE_DIR) + "/fuzz/known/overflow-attribute-message.h5";
  std::ifstream in(p, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  REQUIRE(!bytes.empty());
  auto message = [](const auto& f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  for (const std::string& e : {message([&] { data::read_clip(p); }), message([&] { model::load_fmodel(p); }),
                               message([&] { model::load_calib(p); }),
                               message([&] { Tracker::from_memory(bytes.data(), bytes.size()); })}) {
    INFO(e);
    CHECK(e.find("HDF5 superblock version 0") != std::string::npos);
    CHECK(e.find("refused before libhdf5 opens it") != std::string::npos);
  }
}
