#include "nn/hdf5.h"

#include <fcntl.h>
#include <hdf5.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>

#include "nn/error.h"

namespace diva::h5 {

static_assert(sizeof(hid_t) == sizeof(int64_t), "hid_t must be 64-bit (HDF5 >= 1.10)");

namespace {

// HDF5 keeps its automatic error printing per thread (thread-safe builds), so every
// thread that touches a file switches it off once; errors reach users as diva::Error.
void quiet_hdf5() {
  thread_local bool quiet = false;
  if (!quiet) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    quiet = true;
  }
}

// Closes an HDF5 handle with the right function when it leaves scope.
struct Handle {
  hid_t id = -1;
  herr_t (*closer)(hid_t) = nullptr;
  Handle(hid_t i, herr_t (*c)(hid_t)) : id(i), closer(c) {}
  ~Handle() {
    if (id >= 0 && closer) closer(id);
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  operator hid_t() const { return id; }
};

template <class T> hid_t mem_type();
template <> hid_t mem_type<float>() { return H5T_NATIVE_FLOAT; }
template <> hid_t mem_type<double>() { return H5T_NATIVE_DOUBLE; }
template <> hid_t mem_type<int32_t>() { return H5T_NATIVE_INT32; }
template <> hid_t mem_type<int64_t>() { return H5T_NATIVE_INT64; }
template <> hid_t mem_type<uint8_t>() { return H5T_NATIVE_UINT8; }

// What a dataset or attribute must hold (the schema's type).
enum Kind { kFloat = 0, kInteger = 1, kString = 2, kNumber = 3 /* float or integer */ };
template <class T> constexpr int kind_of() { return std::is_floating_point_v<T> ? kFloat : kInteger; }
const char* kind_name(int k) {
  return k == kFloat ? "floats" : k == kInteger ? "integers" : k == kNumber ? "numbers" : "fixed-length strings";
}

std::string dims_str(const Dims& d) {
  std::string s = "(";
  for (size_t i = 0; i < d.size(); ++i) s += (i ? ", " : "") + std::to_string(d[i]);
  return s + (d.size() == 1 ? ",)" : ")");
}

std::string norm_path(const std::string& name) {
  return name.empty() || name[0] != '/' ? "/" + name : name;
}

// Creation properties of everything we write: links and attributes stay compact, in the
// object header (checksummed in the 1.8 format), never in a fractal heap; no timestamps,
// so the same content gives the same bytes.
hid_t compact_gcpl(hid_t cls) {
  hid_t p = H5Pcreate(cls);
  if (p < 0) return p;
  if (cls != H5P_DATASET_CREATE) H5Pset_link_phase_change(p, 65535, 65534);
  H5Pset_attr_phase_change(p, 65535, 65534);
  H5Pset_obj_track_times(p, 0);
  return p;
}

// The type of a stored number or string is checked against a short list before any
// conversion: standard IEEE floats and two's-complement integers of either byte order;
// fixed-length ASCII / UTF-8 strings.
void check_type(hid_t type, int kind, size_t max_string, const std::string& where) {
  const H5T_class_t cls = H5Tget_class(type);
  DIVA_CHECK(cls != H5T_VLEN && !(cls == H5T_STRING && H5Tis_variable_str(type) > 0), where,
             " holds variable-length data, expected ", kind_name(kind),
             " (variable-length reads go through libhdf5's global heap, which a damaged or hostile "
             "file crashes)");
  if (kind == kString) {
    DIVA_CHECK(cls == H5T_STRING, where, " is not ", kind_name(kind));
    const size_t n = H5Tget_size(type);
    DIVA_CHECK(n >= 1 && n <= max_string, where, " has strings of ", n, " bytes, expected 1 to ", max_string);
    const H5T_cset_t cs = H5Tget_cset(type);
    DIVA_CHECK(cs == H5T_CSET_ASCII || cs == H5T_CSET_UTF8, where, " has strings in an unknown character set");
    return;
  }
  static const hid_t floats[] = {H5T_IEEE_F32LE, H5T_IEEE_F32BE, H5T_IEEE_F64LE, H5T_IEEE_F64BE};
  static const hid_t ints[] = {H5T_STD_I8LE,  H5T_STD_I8BE,  H5T_STD_U8LE,  H5T_STD_U8BE,  H5T_STD_I16LE, H5T_STD_I16BE,
                               H5T_STD_U16LE, H5T_STD_U16BE, H5T_STD_I32LE, H5T_STD_I32BE, H5T_STD_U32LE, H5T_STD_U32BE,
                               H5T_STD_I64LE, H5T_STD_I64BE, H5T_STD_U64LE, H5T_STD_U64BE};
  bool ok = false;
  if ((kind == kFloat || kind == kNumber) && cls == H5T_FLOAT)
    for (hid_t t : floats) ok = ok || H5Tequal(type, t) > 0;
  if ((kind == kInteger || kind == kNumber) && cls == H5T_INTEGER)
    for (hid_t t : ints) ok = ok || H5Tequal(type, t) > 0;
  DIVA_CHECK(ok, where, " is not ", kind_name(kind), " of a standard type (IEEE float32/float64 or 8- to 64-bit integers)");
}

// The extents of a dataspace (rank 0 for a scalar); a null or unreadable space throws.
Dims space_dims(hid_t space, const std::string& where) {
  const H5S_class_t cls = H5Sget_simple_extent_type(space);
  DIVA_CHECK(cls == H5S_SCALAR || cls == H5S_SIMPLE, where, " has no readable shape");
  if (cls == H5S_SCALAR) return {};
  const int r = H5Sget_simple_extent_ndims(space);
  DIVA_CHECK(r >= 0 && r <= H5S_MAX_RANK, where, " has an unreadable rank");
  std::vector<hsize_t> hd(size_t(r), 0);
  DIVA_CHECK(H5Sget_simple_extent_dims(space, hd.data(), nullptr) == r, where, " has an unreadable shape");
  Dims d;
  for (hsize_t e : hd) {
    DIVA_CHECK(e < (hsize_t(1) << 62), where, " has an extent of ", e);
    d.push_back(int64_t(e));
  }
  return d;
}

// Elements of a shape, or -1 when the product would pass 2^62.
int64_t elements(const Dims& d) {
  int64_t n = 1;
  for (int64_t e : d) {
    if (e != 0 && n > (int64_t(1) << 62) / e) return -1;
    n *= e;
  }
  return n;
}

template <class T>
void write_impl(File& f, hid_t file, const std::string& path, const std::string& name, const T* data,
                const Dims& dims) {
  std::vector<hsize_t> hd(dims.begin(), dims.end());
  for (int64_t d : dims) DIVA_CHECK(d >= 0, path, ": dataset ", name, ": negative extent");
  const std::string p = norm_path(name);
  const size_t slash = p.find_last_of('/');
  if (slash > 0) f.create_group(p.substr(0, slash));
  DIVA_CHECK(!f.exists(p), path, ": dataset ", name, " already exists");
  Handle space(H5Screate_simple(int(hd.size()), hd.data(), nullptr), H5Sclose);
  DIVA_CHECK(space >= 0, path, ": cannot make dataspace for ", name);
  Handle dcpl(compact_gcpl(H5P_DATASET_CREATE), H5Pclose);
  Handle ds(H5Dcreate2(file, p.c_str(), mem_type<T>(), space, H5P_DEFAULT, dcpl, H5P_DEFAULT), H5Dclose);
  DIVA_CHECK(ds >= 0, path, ": cannot create dataset ", name);
  int64_t n = 1;
  for (int64_t d : dims) n *= d;
  if (n > 0)
    DIVA_CHECK(H5Dwrite(ds, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0, path,
               ": cannot write dataset ", name);
}

void write_attr_raw(hid_t o, const std::string& path, const std::string& obj, const std::string& key, hid_t type,
                    hid_t space, const void* data) {
  if (H5Aexists(o, key.c_str()) > 0) H5Adelete(o, key.c_str());
  Handle a(H5Acreate2(o, key.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  DIVA_CHECK(a >= 0, path, ": cannot create attribute ", key, " on ", obj);
  DIVA_CHECK(H5Awrite(a, type, data) >= 0, path, ": cannot write attribute ", key, " on ", obj);
}

// The first bytes of an HDF5 file, checked before libhdf5 parses anything: the signature
// at byte 0 (no user block), a superblock version libhdf5 1.10 knows, and 8-byte offsets
// and lengths (what every 64-bit writer uses; other sizes are a rarely used path of the
// library). Returns the superblock version.
int check_superblock(const unsigned char* b, size_t n, const std::string& name, const char* what) {
  static const unsigned char kSignature[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};
  DIVA_CHECK(n >= 16 && std::memcmp(b, kSignature, 8) == 0, name, ": not ", what, " (", n,
             " bytes without the HDF5 signature at the start; truncated, or another format)");
  const int version = b[8];
  DIVA_CHECK(version <= 3, name, ": HDF5 superblock version ", version, " is unknown (truncated or corrupt file?)");
  // Versions 0 and 1: offsets and lengths sizes at bytes 13 and 14; 2 and 3: 9 and 10.
  const int so = version < 2 ? b[13] : b[9], sl = version < 2 ? b[14] : b[10];
  DIVA_CHECK(so == 8 && sl == 8, name, ": HDF5 superblock gives ", so, "-byte offsets and ", sl,
             "-byte lengths; files are read with 8-byte ones only (corrupt file?)");
  return version;
}

// Files from users must have checksummed metadata (superblock 2 or 3, the HDF5 1.8 format
// and later): libhdf5 parses a 1.6-format file's object headers and symbol tables without
// any check, and a damaged one can make it read past its buffers (fuzz/known/), before any
// check of ours could look. So such a file is refused before libhdf5 opens it.
void check_checksummed(int superblock, const std::string& name) {
  DIVA_CHECK(superblock >= 2, name, ": HDF5 superblock version ", superblock,
             ", the HDF5 1.6 file format, whose metadata has no checksums (DivaTrack's version-1 checkpoints and "
             "clips were written so): refused before libhdf5 opens it, since libhdf5 can read past its buffers on "
             "a damaged file of this kind (docs/FORMAT.md, \"Reading files from strangers\"). A checkpoint you "
             "trust can be rewritten in the 1.8 format with `h5repack -L FILE NEW` (Debian's hdf5-tools); a "
             "version-1 clip must be made again");
}

// Resolves a path one link at a time: every link must exist and be a hard link. Returns
// false at the first missing one (an intermediate that is not a group counts as missing).
bool resolve(hid_t file, const std::string& path, const std::string& name) {
  const std::string p = norm_path(name);
  for (size_t pos = 1; pos < p.size();) {
    const size_t next = std::min(p.find('/', pos), p.size());
    if (next > pos) {  // "a//b" has an empty name between the slashes
      const std::string prefix = p.substr(0, next);
      if (H5Lexists(file, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
      H5L_info_t info;
      DIVA_CHECK(H5Lget_info(file, prefix.c_str(), &info, H5P_DEFAULT) >= 0, path, ": cannot read the link ", prefix);
      DIVA_CHECK(info.type == H5L_TYPE_HARD, path, ": ", prefix, " is ",
                 info.type == H5L_TYPE_SOFT       ? "a soft link"
                 : info.type == H5L_TYPE_EXTERNAL ? "an external link"
                                                  : "a user-defined link",
                 "; files are read through hard links only");
    }
    pos = next + 1;
  }
  return true;
}

// Opens an object (group or dataset) for attribute access.
hid_t open_obj(hid_t file, const std::string& path, const std::string& obj) {
  DIVA_CHECK(resolve(file, path, obj), path, ": no object ", obj);
  hid_t o = H5Oopen(file, norm_path(obj).c_str(), H5P_DEFAULT);
  DIVA_CHECK(o >= 0, path, ": cannot open object ", obj);
  return o;
}

}  // namespace

File File::create(const std::string& path) {
  quiet_hdf5();
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  Handle fcpl(compact_gcpl(H5P_FILE_CREATE), H5Pclose);
  // The 1.8 format: superblock 2 and version-2 object headers, all with checksums.
  DIVA_CHECK(fapl >= 0 && fcpl >= 0 && H5Pset_libver_bounds(fapl, H5F_LIBVER_V18, H5F_LIBVER_V18) >= 0, path,
             ": cannot set up the HDF5 file format");
  hid_t id = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
  DIVA_CHECK(id >= 0, path, ": cannot create HDF5 file (does the folder exist and is it writable?)");
  return File(id, path, Mode::Write, 0, -1);
}

File File::open_file(const std::string& path, Mode mode) {
  quiet_hdf5();
  std::error_code ec;
  DIVA_CHECK(std::filesystem::is_regular_file(path, ec), path, ": no such file");
  const uint64_t size = std::filesystem::file_size(path, ec);
  DIVA_CHECK(!ec, path, ": cannot read the file size");
  unsigned char head[16] = {};
  {
    std::ifstream in(path, std::ios::binary);
    in.read(reinterpret_cast<char*>(head), sizeof head);
    DIVA_CHECK(in.gcount() == std::streamsize(sizeof head), path, ": not an HDF5 file (", size,
               " bytes: truncated, or the superblock is unreadable)");
  }
  const int sb = check_superblock(head, sizeof head, path, "an HDF5 file");
  if (mode == Mode::Strict) check_checksummed(sb, path);
  DIVA_CHECK(H5Fis_hdf5(path.c_str()) > 0, path, ": not an HDF5 file (or truncated: the superblock is unreadable)");
  hid_t id = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  DIVA_CHECK(id >= 0, path, ": cannot open HDF5 file (truncated or corrupt?)");
  return File(id, path, mode, size, sb);
}

File File::open(const std::string& path) { return open_file(path, Mode::Strict); }
File File::open_fixture(const std::string& path) { return open_file(path, Mode::Fixture); }

File File::open_image(const void* data, size_t size, const std::string& name) {
  quiet_hdf5();
  DIVA_CHECK(data != nullptr, name, ": not an HDF5 file image (no data)");
  const int sb = check_superblock(static_cast<const unsigned char*>(data), size, name, "an HDF5 file image");
  check_checksummed(sb, name);
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  DIVA_CHECK(fapl >= 0, name, ": cannot create a file-access property list");
  // Core driver without a backing store: nothing touches the disk; the library copies the
  // image into its own buffer (no callbacks), so the caller's memory is not referenced.
  DIVA_CHECK(H5Pset_fapl_core(fapl, 1 << 16, 0) >= 0 && H5Pset_file_image(fapl, const_cast<void*>(data), size) >= 0,
             name, ": cannot set up HDF5's in-memory (core) driver");
  hid_t id = H5Fopen(name.c_str(), H5F_ACC_RDONLY, fapl);
  DIVA_CHECK(id >= 0, name, ": cannot open the in-memory HDF5 image (", size, " bytes; truncated or corrupt?)");
  return File(id, name, Mode::Strict, size, sb);
}

File::File(File&& o) noexcept
    : id_(o.id_), path_(std::move(o.path_)), mode_(o.mode_), size_(o.size_), superblock_(o.superblock_) {
  o.id_ = -1;
}
File& File::operator=(File&& o) noexcept {
  if (this != &o) {
    close();
    id_ = o.id_;
    path_ = std::move(o.path_);
    mode_ = o.mode_;
    size_ = o.size_;
    superblock_ = o.superblock_;
    o.id_ = -1;
  }
  return *this;
}
File::~File() {
  if (id_ >= 0) H5Fclose(id_);
}
void File::close() {
  if (id_ >= 0) {
    if (mode_ == Mode::Write) H5Fflush(id_, H5F_SCOPE_LOCAL);
    H5Fclose(id_);
    id_ = -1;
  }
}

bool File::exists(const std::string& name) const {
  quiet_hdf5();
  DIVA_CHECK(id_ >= 0, path_, ": file is closed");
  return resolve(id_, path_, name);
}

void File::create_group(const std::string& name) {
  const std::string p = norm_path(name);
  if (p == "/" || exists(p)) return;
  const size_t slash = p.find_last_of('/');
  if (slash > 0) create_group(p.substr(0, slash));
  Handle gcpl(compact_gcpl(H5P_GROUP_CREATE), H5Pclose);
  Handle g(H5Gcreate2(id_, p.c_str(), H5P_DEFAULT, gcpl, H5P_DEFAULT), H5Gclose);
  DIVA_CHECK(g >= 0, path_, ": cannot create group ", name);
}

bool File::is_dataset(const std::string& name) const {
  if (!exists(name)) return false;
  H5O_info_t info;
  if (H5Oget_info_by_name2(id_, norm_path(name).c_str(), &info, H5O_INFO_BASIC, H5P_DEFAULT) < 0) return false;
  return info.type == H5O_TYPE_DATASET;
}

std::vector<std::string> File::children(const std::string& group) const {
  DIVA_CHECK(exists(group), path_, ": no group ", group);
  Handle g(H5Gopen2(id_, norm_path(group).c_str(), H5P_DEFAULT), H5Gclose);
  DIVA_CHECK(g >= 0, path_, ": ", group, " is not a group");
  struct Walk {
    std::vector<std::string> names;
    std::string bad;  // the first link that is not a hard link
  } w;
  const herr_t r = H5Literate(
      g, H5_INDEX_NAME, H5_ITER_INC, nullptr,
      [](hid_t, const char* name, const H5L_info_t* info, void* op) -> herr_t {
        Walk& w = *static_cast<Walk*>(op);
        if (info->type != H5L_TYPE_HARD) {
          w.bad = name;
          return 1;
        }
        w.names.push_back(name);
        return int64_t(w.names.size()) > kMaxObjects ? 1 : 0;
      },
      &w);
  DIVA_CHECK(r >= 0, path_, ": cannot list group ", group, " (corrupt file?)");
  DIVA_CHECK(w.bad.empty(), path_, ": ", group, "/", w.bad, " is not a hard link; files are read through hard links only");
  DIVA_CHECK(int64_t(w.names.size()) <= kMaxObjects, path_, ": group ", group, " has more than ", kMaxObjects, " links");
  return w.names;
}

std::vector<std::string> File::datasets(const std::string& group) const {
  const std::string base = norm_path(group);
  DIVA_CHECK(exists(base), path_, ": no group ", group);
  auto object = [&](const std::string& full) {
    H5O_info_t info;
    DIVA_CHECK(H5Oget_info_by_name2(id_, full.c_str(), &info, H5O_INFO_BASIC, H5P_DEFAULT) >= 0, path_,
               ": cannot read the object header of ", full, " (corrupt file?)");
    return info;
  };
  // Objects by address: a second visit is a cycle (or a second link), never walked again.
  std::map<haddr_t, std::string> seen;
  std::vector<std::string> out;
  struct Todo {
    std::string rel;
    int depth;
  };
  std::vector<Todo> stack{{"", 0}};
  seen[object(base).addr] = base;
  while (!stack.empty()) {
    const Todo cur = stack.back();
    stack.pop_back();
    const std::string full = cur.rel.empty() ? base : (base == "/" ? "/" + cur.rel : base + "/" + cur.rel);
    for (const std::string& c : children(full)) {
      const std::string crel = cur.rel.empty() ? c : cur.rel + "/" + c;
      const std::string cfull = full == "/" ? "/" + c : full + "/" + c;
      const H5O_info_t info = object(cfull);
      const auto [it, fresh] = seen.emplace(info.addr, cfull);
      DIVA_CHECK(fresh, path_, ": ", cfull, " links to the object already reached as ", it->second,
                 " (a hard-link cycle or a shared object; files are trees)");
      DIVA_CHECK(int64_t(seen.size()) <= kMaxObjects, path_, ": more than ", kMaxObjects, " objects below ", group);
      if (info.type == H5O_TYPE_DATASET) {
        out.push_back(crel);
      } else {
        DIVA_CHECK(info.type == H5O_TYPE_GROUP, path_, ": ", cfull, " is neither a group nor a dataset");
        DIVA_CHECK(cur.depth + 1 < kMaxDepth, path_, ": groups below ", group, " nest deeper than ", kMaxDepth);
        stack.push_back({crel, cur.depth + 1});
      }
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

void File::write(const std::string& n, const float* d, const Dims& dims) { quiet_hdf5(); write_impl(*this, id_, path_, n, d, dims); }
void File::write(const std::string& n, const double* d, const Dims& dims) { write_impl(*this, id_, path_, n, d, dims); }
void File::write(const std::string& n, const int32_t* d, const Dims& dims) { write_impl(*this, id_, path_, n, d, dims); }
void File::write(const std::string& n, const int64_t* d, const Dims& dims) { write_impl(*this, id_, path_, n, d, dims); }
void File::write(const std::string& n, const uint8_t* d, const Dims& dims) { write_impl(*this, id_, path_, n, d, dims); }

void File::write_tensor(const std::string& name, const nn::Tensor& t) {
  const Dims dims = t.shape().vec();
  if (t.dtype() == nn::DType::F32) write(name, t.data<float>(), dims);
  else write(name, t.data<double>(), dims);
}

void File::write_strings(const std::string& name, const std::vector<std::string>& values) {
  size_t len = 1;
  for (const std::string& s : values) len = std::max(len, s.size());
  DIVA_CHECK(len <= kMaxStringBytes, path_, ": a string of ", len, " bytes in ", name, " (at most ", kMaxStringBytes, ")");
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, len);
  H5Tset_strpad(type, H5T_STR_NULLPAD);
  H5Tset_cset(type, H5T_CSET_UTF8);
  const std::string p = norm_path(name);
  const size_t slash = p.find_last_of('/');
  if (slash > 0) create_group(p.substr(0, slash));
  hsize_t n = values.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose);
  Handle dcpl(compact_gcpl(H5P_DATASET_CREATE), H5Pclose);
  Handle ds(H5Dcreate2(id_, p.c_str(), type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT), H5Dclose);
  DIVA_CHECK(ds >= 0, path_, ": cannot create string dataset ", name);
  std::vector<char> buf(len * values.size(), '\0');
  for (size_t i = 0; i < values.size(); ++i) std::memcpy(buf.data() + i * len, values[i].data(), values[i].size());
  if (n) DIVA_CHECK(H5Dwrite(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0, path_, ": cannot write ", name);
}

Dims File::dims(const std::string& name) const {
  quiet_hdf5();
  DIVA_CHECK(is_dataset(name), path_, ": missing dataset ", name);
  Handle ds(H5Dopen2(id_, norm_path(name).c_str(), H5P_DEFAULT), H5Dclose);
  DIVA_CHECK(ds >= 0, path_, ": cannot open dataset ", name);
  Handle space(H5Dget_space(ds), H5Sclose);
  return space_dims(space, path_ + ": dataset " + name);
}

// Opens a dataset after checking, in order, its type against `kind`, its shape against
// `expect` (when given) and its storage against the file, so that H5Dread reads exactly
// what the file holds. Returns the open dataset; `got` its shape, `elem` the bytes of one
// stored element.
int64_t File::open_dataset(const std::string& name, int kind, const Dims& expect, Dims& got, size_t& elem) const {
  quiet_hdf5();
  const std::string where = path_ + ": dataset " + name;
  DIVA_CHECK(is_dataset(name), path_, ": missing dataset ", name);
  Handle ds(H5Dopen2(id_, norm_path(name).c_str(), H5P_DEFAULT), H5Dclose);
  DIVA_CHECK(ds >= 0, path_, ": cannot open dataset ", name, " (corrupt file?)");
  {
    Handle ftype(H5Dget_type(ds), H5Tclose);
    DIVA_CHECK(ftype >= 0, where, " has an unreadable type");
    check_type(ftype, kind, kMaxStringBytes, where);
    elem = H5Tget_size(ftype);
  }
  {
    Handle space(H5Dget_space(ds), H5Sclose);
    got = space_dims(space, where);
  }
  if (!expect.empty()) {
    bool ok = got.size() == expect.size();
    for (size_t i = 0; ok && i < got.size(); ++i) ok = expect[i] < 0 || expect[i] == got[i];
    DIVA_CHECK(ok, where, " has shape ", dims_str(got), ", expected ", dims_str(expect));
  }
  const int64_t n = elements(got);
  DIVA_CHECK(n >= 0 && elem > 0 && uint64_t(n) <= (uint64_t(1) << 62) / elem, where, " declares ", dims_str(got),
             " elements, more than any file holds");
  const uint64_t bytes = uint64_t(n) * elem;
  Handle dcpl(H5Dget_create_plist(ds), H5Pclose);
  DIVA_CHECK(dcpl >= 0, where, " has unreadable storage properties");
  DIVA_CHECK(H5Pget_external_count(dcpl) == 0, where, " keeps its data in external files; files are read whole");
  const H5D_layout_t layout = H5Pget_layout(dcpl);
  const int nfilters = H5Pget_nfilters(dcpl);
  if (mode_ == Mode::Fixture && layout == H5D_CHUNKED) {
    for (int i = 0; i < nfilters; ++i) {
      unsigned flags = 0;
      size_t ncd = 0;
      const H5Z_filter_t id = H5Pget_filter2(dcpl, unsigned(i), &flags, &ncd, nullptr, 0, nullptr, nullptr);
      DIVA_CHECK(id == H5Z_FILTER_DEFLATE || id == H5Z_FILTER_SHUFFLE, where, " uses HDF5 filter ", id,
                 " (fixtures use deflate and shuffle only)");
    }
    const hid_t out = ds.id;
    ds.id = -1;  // handed to the caller
    return out;
  }
  DIVA_CHECK(layout == H5D_CONTIGUOUS || layout == H5D_COMPACT, where,
             " is stored chunked or virtual; files are read with contiguous or compact datasets only");
  DIVA_CHECK(nfilters == 0, where, " is compressed or filtered; files are read with unfiltered datasets only");
  if (bytes > 0) {
    const hsize_t stored = H5Dget_storage_size(ds);
    DIVA_CHECK(stored == bytes, where, " stores ", stored, " bytes for ", dims_str(got), " x ", elem, " = ", bytes,
               " (truncated or corrupt file?)");
    if (layout == H5D_CONTIGUOUS) {
      const haddr_t at = H5Dget_offset(ds);
      DIVA_CHECK(at != HADDR_UNDEF && at <= size_ && bytes <= size_ - at, where, " has its ", bytes,
                 " bytes of data at offset ", at, ", past the end of the ", size_, "-byte file (truncated?)");
    }
  }
  const hid_t out = ds.id;
  ds.id = -1;  // handed to the caller
  return out;
}

template <class T>
std::vector<T> File::read(const std::string& name, const Dims& expect, Dims* got) const {
  Dims d;
  size_t elem = 0;
  Handle ds(open_dataset(name, kind_of<T>(), expect, d, elem), H5Dclose);
  const int64_t n = elements(d);
  std::vector<T> out(static_cast<size_t>(n));
  if (n > 0)
    DIVA_CHECK(H5Dread(ds, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) >= 0, path_,
               ": cannot read dataset ", name, " (truncated or corrupt file?)");
  if constexpr (std::is_floating_point_v<T>) {
    for (size_t i = 0; i < out.size(); ++i)
      DIVA_CHECK(std::isfinite(out[i]), path_, ": dataset ", name, " holds a NaN or Inf at element ", i, " of ",
                 dims_str(d));
  }
  if (got) *got = d;
  return out;
}

template std::vector<float> File::read<float>(const std::string&, const Dims&, Dims*) const;
template std::vector<double> File::read<double>(const std::string&, const Dims&, Dims*) const;
template std::vector<int32_t> File::read<int32_t>(const std::string&, const Dims&, Dims*) const;
template std::vector<int64_t> File::read<int64_t>(const std::string&, const Dims&, Dims*) const;
template std::vector<uint8_t> File::read<uint8_t>(const std::string&, const Dims&, Dims*) const;

nn::Tensor File::read_tensor(const std::string& name, nn::DType dtype, const Dims& expect) const {
  Dims d;
  if (dtype == nn::DType::F32) {
    std::vector<float> v = read<float>(name, expect, &d);
    return nn::Tensor::from_vector(v, nn::Shape(d));
  }
  std::vector<double> v = read<double>(name, expect, &d);
  return nn::Tensor::from_vector(v, nn::Shape(d));
}

std::vector<std::string> File::read_strings(const std::string& name, int64_t max_count) const {
  Dims d;
  size_t len = 0;
  Handle ds(open_dataset(name, kString, {-1}, d, len), H5Dclose);
  DIVA_CHECK(d[0] <= max_count, path_, ": dataset ", name, " holds ", d[0], " strings, at most ", max_count, " expected");
  Handle ftype(H5Dget_type(ds), H5Tclose);
  std::vector<char> buf(len * size_t(d[0]) + 1, 0);
  if (d[0])
    DIVA_CHECK(H5Dread(ds, ftype, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0, path_, ": cannot read ", name);
  std::vector<std::string> out;
  for (int64_t i = 0; i < d[0]; ++i) {
    std::string s(buf.data() + i * int64_t(len), len);
    s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
    out.push_back(s);
  }
  return out;
}

void File::set_attr(const std::string& obj, const std::string& key, const std::string& value) {
  DIVA_CHECK(value.size() <= kMaxStringBytes, path_, ": attribute ", key, " of ", value.size(), " bytes (at most ",
             kMaxStringBytes, ")");
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, std::max<size_t>(1, value.size()));
  H5Tset_cset(type, H5T_CSET_UTF8);
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  std::string buf = value.empty() ? std::string(1, '\0') : value;
  Handle o(open_obj(id_, path_, obj), H5Oclose);
  write_attr_raw(o, path_, obj, key, type, space, buf.data());
}

void File::set_attr(const std::string& obj, const std::string& key, double value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle o(open_obj(id_, path_, obj), H5Oclose);
  write_attr_raw(o, path_, obj, key, H5T_NATIVE_DOUBLE, space, &value);
}

void File::set_attr(const std::string& obj, const std::string& key, int64_t value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle o(open_obj(id_, path_, obj), H5Oclose);
  write_attr_raw(o, path_, obj, key, H5T_NATIVE_INT64, space, &value);
}

void File::set_attr(const std::string& obj, const std::string& key, const std::vector<int64_t>& v) {
  hsize_t n = v.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose);
  Handle o(open_obj(id_, path_, obj), H5Oclose);
  write_attr_raw(o, path_, obj, key, H5T_NATIVE_INT64, space, v.data());
}

bool File::has_attr(const std::string& obj, const std::string& key) const {
  if (!exists(obj)) return false;
  Handle o(open_obj(id_, path_, obj), H5Oclose);
  return H5Aexists(o, key.c_str()) > 0;
}

namespace {
// An open attribute whose type is `kind` and whose dataspace holds `count` elements
// (count < 0: a 1-D array of at most -count); `n` gets the element count.
struct Attr {
  Handle obj, attr;
  int64_t n = 0;
  std::string where;
  Attr(hid_t file, const std::string& path, const std::string& o, const std::string& key, int kind, int64_t count)
      : obj(open_obj(file, path, o), H5Oclose), attr(-1, H5Aclose), where(path + ": attribute " + key + " on " + o) {
    DIVA_CHECK(H5Aexists(obj, key.c_str()) > 0, path, ": missing attribute ", key, " on ", o);
    attr.id = H5Aopen(obj, key.c_str(), H5P_DEFAULT);
    DIVA_CHECK(attr.id >= 0, path, ": cannot open attribute ", key, " on ", o);
    {
      Handle type(H5Aget_type(attr), H5Tclose);
      DIVA_CHECK(type >= 0, where, " has an unreadable type");
      check_type(type, kind, kMaxStringBytes, where);
    }
    Handle space(H5Aget_space(attr), H5Sclose);
    const Dims d = space_dims(space, where);
    n = elements(d);
    if (count >= 0)
      DIVA_CHECK(n == count, where, " holds ", n, " values, expected ", count);
    else
      DIVA_CHECK(d.size() == 1 && n <= -count, where, " has shape ", dims_str(d), ", expected at most ", -count,
                 " values in one dimension");
  }
};
}  // namespace

std::string File::attr_string(const std::string& obj, const std::string& key) const {
  Attr a(id_, path_, obj, key, kString, 1);
  Handle ftype(H5Aget_type(a.attr), H5Tclose);
  const size_t len = H5Tget_size(ftype);
  std::string s(len, '\0');
  DIVA_CHECK(H5Aread(a.attr, ftype, s.data()) >= 0, path_, ": cannot read attribute ", key);
  s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
  return s;
}

double File::attr_double(const std::string& obj, const std::string& key) const {
  Attr a(id_, path_, obj, key, kNumber, 1);  // integers convert exactly up to 2^53
  double v = 0;
  DIVA_CHECK(H5Aread(a.attr, H5T_NATIVE_DOUBLE, &v) >= 0, path_, ": cannot read attribute ", key);
  return v;
}

int64_t File::attr_int(const std::string& obj, const std::string& key) const {
  Attr a(id_, path_, obj, key, kInteger, 1);
  int64_t v = 0;
  DIVA_CHECK(H5Aread(a.attr, H5T_NATIVE_INT64, &v) >= 0, path_, ": cannot read attribute ", key);
  return v;
}

std::vector<int64_t> File::attr_ints(const std::string& obj, const std::string& key, int64_t max_count) const {
  Attr a(id_, path_, obj, key, kInteger, -max_count);
  std::vector<int64_t> v(static_cast<size_t>(a.n));
  if (a.n) DIVA_CHECK(H5Aread(a.attr, H5T_NATIVE_INT64, v.data()) >= 0, path_, ": cannot read attribute ", key);
  return v;
}

void write_atomically(const std::string& path, const std::function<void(File&)>& write) {
  remove_stale_temporaries(path);
  // Per process, so two processes writing the same file never share a temporary.
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  try {
    File f = File::create(tmp);
    write(f);
    f.close();
    // Make the bytes durable before the rename makes them visible under `path`.
    const int fd = ::open(tmp.c_str(), O_RDONLY);
    if (fd >= 0) {
      ::fsync(fd);
      ::close(fd);
    }
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    DIVA_FAIL(path, ": cannot rename the temporary file into place: ", ec.message());
  }
}

std::vector<std::string> remove_stale_temporaries(const std::string& path) {
  namespace fs = std::filesystem;
  std::vector<std::string> removed;
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string prefix = target.filename().string() + ".tmp.";
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string digits = name.substr(prefix.size());
    if (digits.size() > 9 || !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
      continue;
    const long pid = std::stol(digits);
    const bool alive = pid == long(::getpid()) || (pid > 0 && (::kill(pid_t(pid), 0) == 0 || errno == EPERM));
    std::error_code rm;
    if (!alive && e.is_regular_file(rm) && fs::remove(e.path(), rm)) removed.push_back(e.path().string());
  }
  std::sort(removed.begin(), removed.end());
  return removed;
}

}  // namespace diva::h5
