// The HDF5 layer: exact round trips, shape checks, and clear errors on bad files.
#include <catch2/catch.hpp>

#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>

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
  CHECK(file.read_strings("names", 3) == std::vector<std::string>{"Pelvis", "L5", ""});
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

// Files from strangers (issue 18): everything below is refused before libhdf5 reads the
// data concerned, with a message naming the file and the object.
namespace {
// A file made with the raw C API, for the shapes our writer never makes (in the 1.8
// format: a 1.6-format file is refused at open, before any of these checks).
hid_t v18_fapl() {
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_libver_bounds(fapl, H5F_LIBVER_V18, H5F_LIBVER_V18);
  return fapl;
}
struct RawFile {
  hid_t fapl = v18_fapl();
  hid_t id;
  explicit RawFile(const std::string& p) : id(H5Fcreate(p.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl)) {}
  RawFile(const RawFile&) = delete;
  RawFile& operator=(const RawFile&) = delete;
  ~RawFile() {
    H5Fclose(id);
    H5Pclose(fapl);
  }
  void floats(const char* name, hsize_t n, hid_t dcpl = H5P_DEFAULT, bool write = true) {
    hid_t space = H5Screate_simple(1, &n, nullptr);
    hid_t ds = H5Dcreate2(id, name, H5T_IEEE_F32LE, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    std::vector<float> v(n, 1.f);
    if (write) H5Dwrite(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    H5Dclose(ds);
    H5Sclose(space);
  }
};
}  // namespace

TEST_CASE("hdf5: written files use the checksummed 1.8 format with compact links", "[hdf5]") {
  const std::string p = tmp_path("format.h5");
  {
    h5::File f = h5::File::create(p);
    for (int i = 0; i < 40; ++i) {
      const float v = float(i);
      f.write("g/d" + std::to_string(i), &v, {1});
      f.set_attr("/", "a" + std::to_string(i), int64_t(i));
    }
  }
  h5::File f = h5::File::open(p);
  CHECK(f.superblock_version() == 2);
  CHECK(f.size() == std::filesystem::file_size(p));
  CHECK(f.datasets().size() == 40);
  CHECK(f.attr_int("/", "a39") == 39);
  // 40 links and 40 attributes, still in the object headers (no fractal heap).
  const hid_t id = H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  H5G_info_t gi;
  REQUIRE(H5Gget_info_by_name(id, "/g", &gi, H5P_DEFAULT) >= 0);
  CHECK(gi.storage_type == H5G_STORAGE_TYPE_COMPACT);
  H5O_info_t oi;
  REQUIRE(H5Oget_info_by_name2(id, "/", &oi, H5O_INFO_HDR | H5O_INFO_META_SIZE | H5O_INFO_NUM_ATTRS, H5P_DEFAULT) >= 0);
  CHECK(oi.hdr.version == 2);
  CHECK(oi.num_attrs == 40);
  CHECK(oi.meta_size.attr.heap_size == 0);  // no dense attribute storage
  CHECK(oi.meta_size.attr.index_size == 0);
  CHECK(gi.nlinks == 40);
  H5Fclose(id);
}

TEST_CASE("hdf5: soft and external links are refused", "[hdf5]") {
  const std::string p = tmp_path("links.h5");
  {
    RawFile f(p);
    f.floats("/x", 3);
    H5Lcreate_soft("/x", f.id, "/soft", H5P_DEFAULT, H5P_DEFAULT);
    H5Lcreate_external("elsewhere.h5", "/secret", f.id, "/ext", H5P_DEFAULT, H5P_DEFAULT);
  }
  h5::File f = h5::File::open(p);
  CHECK(f.read<float>("x").size() == 3);
  CHECK(error_of([&] { f.read<float>("soft"); }).find("/soft is a soft link") != std::string::npos);
  CHECK(error_of([&] { f.exists("ext"); }).find("/ext is an external link") != std::string::npos);
  CHECK(error_of([&] { f.datasets(); }).find("is not a hard link") != std::string::npos);
}

TEST_CASE("hdf5: variable-length, foreign-typed, chunked, filtered and external datasets are refused", "[hdf5]") {
  const std::string p = tmp_path("storage.h5"), ext = tmp_path("storage.raw");
  {
    RawFile f(p);
    hsize_t n = 2;
    hid_t space = H5Screate_simple(1, &n, nullptr);
    hid_t vstr = H5Tcopy(H5T_C_S1);
    H5Tset_size(vstr, H5T_VARIABLE);
    hid_t ds = H5Dcreate2(f.id, "/vlen", vstr, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    const char* s[2] = {"a", "b"};
    H5Dwrite(ds, vstr, H5S_ALL, H5S_ALL, H5P_DEFAULT, s);
    H5Dclose(ds);
    hid_t odd = H5Tcopy(H5T_IEEE_F32LE);
    H5Tset_precision(odd, 24);  // a float type of no standard layout
    H5Tset_fields(odd, 23, 15, 8, 0, 15);
    ds = H5Dcreate2(f.id, "/oddfloat", odd, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Dclose(ds);
    hid_t chunked = H5Pcreate(H5P_DATASET_CREATE);
    hsize_t c = 4;
    H5Pset_chunk(chunked, 1, &c);
    f.floats("/chunked", 8, chunked);
    H5Pset_deflate(chunked, 6);
    f.floats("/deflated", 8, chunked);
    hid_t external = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_external(external, ext.c_str(), 0, 4 * 4);
    f.floats("/external", 4, external);
    for (hid_t h : {space}) H5Sclose(h);
    for (hid_t h : {vstr, odd}) H5Tclose(h);
    for (hid_t h : {chunked, external}) H5Pclose(h);
    f.floats("/unwritten", hsize_t(1) << 28, H5P_DEFAULT, false);  // declares 1 GiB, holds nothing
    f.floats("/ints_here", 2);
  }
  h5::File f = h5::File::open(p);
  CHECK(error_of([&] { f.read_strings("vlen", 10); }).find("variable-length") != std::string::npos);
  CHECK(error_of([&] { f.read<float>("oddfloat"); }).find("standard type") != std::string::npos);
  CHECK(error_of([&] { f.read<float>("chunked"); }).find("chunked") != std::string::npos);
  CHECK(error_of([&] { f.read<float>("deflated"); }).find("chunked") != std::string::npos);
  CHECK(error_of([&] { f.read<float>("external"); }).find("external files") != std::string::npos);
  CHECK(error_of([&] { f.read<float>("unwritten"); }).find("stores 0 bytes") != std::string::npos);
  CHECK(error_of([&] { f.read<int32_t>("ints_here"); }).find("is not integers") != std::string::npos);
  CHECK(error_of([&] { f.read_strings("ints_here", 10); }).find("is not fixed-length strings") != std::string::npos);
  // Test fixtures from h5py may be chunked and deflated (never a user's file).
  h5::File fx = h5::File::open_fixture(p);
  CHECK(fx.read<float>("deflated") == std::vector<float>(8, 1.f));
  CHECK(!error_of([&] { fx.read<float>("external"); }).empty());
}

TEST_CASE("hdf5: NaN and Inf values, shapes past the schema and array attributes are refused", "[hdf5]") {
  const std::string p = tmp_path("values.h5");
  {
    h5::File f = h5::File::create(p);
    const double bad[3] = {1.0, INFINITY, 2.0};
    f.write("bad", bad, {3});
    f.write_strings("names", {"a", "b", "c"});
    f.set_attr("/", "triple", std::vector<int64_t>{1, 2, 3});
    f.set_attr("/", "text", std::string("hello"));
  }
  h5::File f = h5::File::open(p);
  CHECK(error_of([&] { f.read<double>("bad"); }).find("dataset bad holds a NaN or Inf at element 1 of (3,)") !=
        std::string::npos);
  CHECK(error_of([&] { f.read<int64_t>("bad", {3}); }).find("is not integers") != std::string::npos);
  CHECK(error_of([&] { f.read_strings("names", 2); }).find("holds 3 strings, at most 2") != std::string::npos);
  // An array where a scalar belongs would overflow the scalar it is read into.
  CHECK(error_of([&] { f.attr_int("/", "triple"); }).find("holds 3 values, expected 1") != std::string::npos);
  CHECK(error_of([&] { f.attr_double("/", "triple"); }).find("holds 3 values, expected 1") != std::string::npos);
  CHECK(error_of([&] { f.attr_ints("/", "triple", 2); }).find("at most 2 values") != std::string::npos);
  CHECK(error_of([&] { f.attr_int("/", "text"); }).find("is not integers") != std::string::npos);
  CHECK(error_of([&] { f.attr_string("/", "triple"); }).find("is not fixed-length strings") != std::string::npos);
}

TEST_CASE("hdf5: unknown and unchecksummed superblocks are refused before libhdf5 opens the file", "[hdf5]") {
  const std::string p = tmp_path("sb.h5");
  {
    h5::File f = h5::File::create(p);
    f.set_attr("/", "v", int64_t(1));
  }
  std::ifstream in(p, std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  auto patched = [&](size_t at, char v) {
    std::vector<char> b = bytes;
    b[at] = v;
    const std::string q = tmp_path("sb_patched.h5");
    std::ofstream(q, std::ios::binary).write(b.data(), std::streamsize(b.size()));
    return error_of([&] { h5::File::open(q); }) + " | " + error_of([&] { h5::File::open_image(b.data(), b.size(), "img"); });
  };
  CHECK(patched(8, 7).find("superblock version 7 is unknown") != std::string::npos);
  CHECK(patched(9, 4).find("4-byte offsets") != std::string::npos);
  CHECK(patched(1, 'X').find("without the HDF5 signature") != std::string::npos);
  // The HDF5 1.6 format (libhdf5's default: superblock 0, no metadata checksums) too, from
  // a file and from an image; the fixture reader (tests only) takes it.
  const std::string old = tmp_path("sb0.h5");
  {
    const hid_t id = H5Fcreate(old.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    REQUIRE(id >= 0);
    H5Fclose(id);
  }
  std::ifstream old_in(old, std::ios::binary);
  const std::vector<char> old_bytes((std::istreambuf_iterator<char>(old_in)), std::istreambuf_iterator<char>());
  REQUIRE(old_bytes.size() > 8);
  CHECK(old_bytes[8] == 0);
  for (const std::string& e : {error_of([&] { h5::File::open(old); }),
                               error_of([&] { h5::File::open_image(old_bytes.data(), old_bytes.size(), "img"); })}) {
    INFO(e);
    CHECK(e.find("superblock version 0, the HDF5 1.6 file format, whose metadata has no checksums") !=
          std::string::npos);
  }
  CHECK(h5::File::open_fixture(old).superblock_version() == 0);
}

TEST_CASE("hdf5: stale temporaries of dead processes are removed, live ones kept", "[hdf5]") {
  const std::string p = tmp_path("stale/out.h5");
  std::filesystem::create_directories(std::filesystem::path(p).parent_path());
  const pid_t dead = fork();
  if (dead == 0) _exit(0);
  waitpid(dead, nullptr, 0);
  const std::string stale = p + ".tmp." + std::to_string(dead), mine = p + ".tmp." + std::to_string(getpid()),
                    live = p + ".tmp.1", other = p + "x.tmp." + std::to_string(dead), word = p + ".tmp.12ab";
  for (const std::string& f : {stale, mine, live, other, word}) std::ofstream(f) << "x";
  CHECK(h5::remove_stale_temporaries(p) == std::vector<std::string>{stale});
  for (const std::string& f : {mine, live, other, word}) CHECK(std::filesystem::exists(f));
  // write_atomically cleans up its own path's before it writes.
  std::ofstream(stale) << "x";
  h5::write_atomically(p, [](h5::File& f) { f.set_attr("/", "v", int64_t(1)); });
  CHECK(!std::filesystem::exists(stale));
}
