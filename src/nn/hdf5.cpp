#include "nn/hdf5.h"

#include <fcntl.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>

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

std::string dims_str(const Dims& d) {
  std::string s = "(";
  for (size_t i = 0; i < d.size(); ++i) s += (i ? ", " : "") + std::to_string(d[i]);
  return s + (d.size() == 1 ? ",)" : ")");
}

std::string norm_path(const std::string& name) {
  return name.empty() || name[0] != '/' ? "/" + name : name;
}

template <class T>
void write_impl(hid_t file, const std::string& path, const std::string& name, const T* data,
                const Dims& dims) {
  std::vector<hsize_t> hd(dims.begin(), dims.end());
  for (int64_t d : dims) DIVA_CHECK(d >= 0, path, ": dataset ", name, ": negative extent");
  Handle space(H5Screate_simple(int(hd.size()), hd.data(), nullptr), H5Sclose);
  DIVA_CHECK(space >= 0, path, ": cannot make dataspace for ", name);
  Handle lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
  H5Pset_create_intermediate_group(lcpl, 1);
  const std::string p = norm_path(name);
  DIVA_CHECK(H5Lexists(file, p.c_str(), H5P_DEFAULT) <= 0, path, ": dataset ", name,
             " already exists");
  Handle ds(H5Dcreate2(file, p.c_str(), mem_type<T>(), space, lcpl, H5P_DEFAULT, H5P_DEFAULT),
            H5Dclose);
  DIVA_CHECK(ds >= 0, path, ": cannot create dataset ", name);
  int64_t n = 1;
  for (int64_t d : dims) n *= d;
  if (n > 0)
    DIVA_CHECK(H5Dwrite(ds, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0, path,
               ": cannot write dataset ", name);
}

// Opens an object (group or dataset) for attribute access.
hid_t open_obj(hid_t file, const std::string& path, const std::string& obj) {
  const std::string p = norm_path(obj);
  if (p != "/") {
    DIVA_CHECK(H5Lexists(file, p.c_str(), H5P_DEFAULT) > 0, path, ": no object ", obj);
  }
  hid_t o = H5Oopen(file, p.c_str(), H5P_DEFAULT);
  DIVA_CHECK(o >= 0, path, ": cannot open object ", obj);
  return o;
}

void write_attr_raw(hid_t file, const std::string& path, const std::string& obj,
                    const std::string& key, hid_t type, hid_t space, const void* data) {
  Handle o(open_obj(file, path, obj), H5Oclose);
  if (H5Aexists(o, key.c_str()) > 0) H5Adelete(o, key.c_str());
  Handle a(H5Acreate2(o, key.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  DIVA_CHECK(a >= 0, path, ": cannot create attribute ", key, " on ", obj);
  DIVA_CHECK(H5Awrite(a, type, data) >= 0, path, ": cannot write attribute ", key, " on ", obj);
}

}  // namespace

File File::create(const std::string& path) {
  quiet_hdf5();
  hid_t id = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  DIVA_CHECK(id >= 0, path, ": cannot create HDF5 file (does the folder exist and is it writable?)");
  return File(id, path);
}

File File::open(const std::string& path, bool writable) {
  quiet_hdf5();
  std::error_code ec;
  DIVA_CHECK(std::filesystem::is_regular_file(path, ec), path, ": no such file");
  DIVA_CHECK(H5Fis_hdf5(path.c_str()) > 0, path,
             ": not an HDF5 file (or truncated: the superblock is unreadable)");
  hid_t id = H5Fopen(path.c_str(), writable ? H5F_ACC_RDWR : H5F_ACC_RDONLY, H5P_DEFAULT);
  DIVA_CHECK(id >= 0, path, ": cannot open HDF5 file (truncated or corrupt?)");
  return File(id, path);
}

File File::open_image(const void* data, size_t size, const std::string& name) {
  quiet_hdf5();
  static const unsigned char kSignature[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};
  DIVA_CHECK(data != nullptr && size >= sizeof kSignature && std::memcmp(data, kSignature, sizeof kSignature) == 0,
             name, ": not an HDF5 file image (", size, " bytes without the HDF5 signature at the start)");
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  DIVA_CHECK(fapl >= 0, name, ": cannot create a file-access property list");
  // Core driver without a backing store: nothing touches the disk; the library copies the
  // image into its own buffer (no callbacks), so the caller's memory is not referenced.
  DIVA_CHECK(H5Pset_fapl_core(fapl, 1 << 16, 0) >= 0 && H5Pset_file_image(fapl, const_cast<void*>(data), size) >= 0,
             name, ": cannot set up HDF5's in-memory (core) driver");
  hid_t id = H5Fopen(name.c_str(), H5F_ACC_RDONLY, fapl);
  DIVA_CHECK(id >= 0, name, ": cannot open the in-memory HDF5 image (", size, " bytes; truncated or corrupt?)");
  return File(id, name);
}

File::File(File&& o) noexcept : id_(o.id_), path_(std::move(o.path_)) { o.id_ = -1; }
File& File::operator=(File&& o) noexcept {
  if (this != &o) {
    close();
    id_ = o.id_;
    path_ = std::move(o.path_);
    o.id_ = -1;
  }
  return *this;
}
File::~File() {
  if (id_ >= 0) H5Fclose(id_);
}
void File::close() {
  if (id_ >= 0) {
    H5Fflush(id_, H5F_SCOPE_LOCAL);
    H5Fclose(id_);
    id_ = -1;
  }
}

bool File::exists(const std::string& name) const {
  quiet_hdf5();
  DIVA_CHECK(id_ >= 0, path_, ": file is closed");
  const std::string p = norm_path(name);
  if (p == "/") return true;
  // H5Lexists fails (rather than returning false) when an intermediate link is missing.
  size_t pos = 1;
  while (true) {
    const size_t next = p.find('/', pos);
    const std::string prefix = p.substr(0, next);
    if (H5Lexists(id_, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    if (next == std::string::npos) return true;
    pos = next + 1;
  }
}

void File::create_group(const std::string& name) {
  if (exists(name)) return;
  Handle lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
  H5Pset_create_intermediate_group(lcpl, 1);
  Handle g(H5Gcreate2(id_, norm_path(name).c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
  DIVA_CHECK(g >= 0, path_, ": cannot create group ", name);
}

bool File::is_dataset(const std::string& name) const {
  if (!exists(name)) return false;
  H5O_info_t info;
  if (H5Oget_info_by_name(id_, norm_path(name).c_str(), &info, H5P_DEFAULT) < 0) return false;
  return info.type == H5O_TYPE_DATASET;
}

std::vector<std::string> File::children(const std::string& group) const {
  DIVA_CHECK(exists(group), path_, ": no group ", group);
  Handle g(H5Gopen2(id_, norm_path(group).c_str(), H5P_DEFAULT), H5Gclose);
  DIVA_CHECK(g >= 0, path_, ": ", group, " is not a group");
  std::vector<std::string> names;
  H5Literate(g, H5_INDEX_NAME, H5_ITER_INC, nullptr,
             [](hid_t, const char* name, const H5L_info_t*, void* op) -> herr_t {
               static_cast<std::vector<std::string>*>(op)->push_back(name);
               return 0;
             },
             &names);
  return names;
}

std::vector<std::string> File::datasets(const std::string& group) const {
  std::vector<std::string> out;
  std::vector<std::string> stack{""};
  const std::string base = norm_path(group);
  while (!stack.empty()) {
    const std::string rel = stack.back();
    stack.pop_back();
    const std::string full = rel.empty() ? base : (base == "/" ? "/" + rel : base + "/" + rel);
    for (const std::string& c : children(full)) {
      const std::string crel = rel.empty() ? c : rel + "/" + c;
      const std::string cfull = full == "/" ? "/" + c : full + "/" + c;
      if (is_dataset(cfull)) out.push_back(crel);
      else stack.push_back(crel);
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

void File::write(const std::string& n, const float* d, const Dims& dims) { quiet_hdf5(); write_impl(id_, path_, n, d, dims); }
void File::write(const std::string& n, const double* d, const Dims& dims) { write_impl(id_, path_, n, d, dims); }
void File::write(const std::string& n, const int32_t* d, const Dims& dims) { write_impl(id_, path_, n, d, dims); }
void File::write(const std::string& n, const int64_t* d, const Dims& dims) { write_impl(id_, path_, n, d, dims); }
void File::write(const std::string& n, const uint8_t* d, const Dims& dims) { write_impl(id_, path_, n, d, dims); }

void File::write_tensor(const std::string& name, const nn::Tensor& t) {
  const Dims dims = t.shape().vec();
  if (t.dtype() == nn::DType::F32) write(name, t.data<float>(), dims);
  else write(name, t.data<double>(), dims);
}

void File::write_strings(const std::string& name, const std::vector<std::string>& values) {
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, H5T_VARIABLE);
  H5Tset_cset(type, H5T_CSET_UTF8);
  hsize_t n = values.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose);
  Handle lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
  H5Pset_create_intermediate_group(lcpl, 1);
  Handle ds(H5Dcreate2(id_, norm_path(name).c_str(), type, space, lcpl, H5P_DEFAULT, H5P_DEFAULT),
            H5Dclose);
  DIVA_CHECK(ds >= 0, path_, ": cannot create string dataset ", name);
  std::vector<const char*> ptrs;
  for (const std::string& s : values) ptrs.push_back(s.c_str());
  if (n) DIVA_CHECK(H5Dwrite(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, ptrs.data()) >= 0, path_,
                    ": cannot write ", name);
}

Dims File::dims(const std::string& name) const {
  quiet_hdf5();
  DIVA_CHECK(is_dataset(name), path_, ": missing dataset ", name);
  Handle ds(H5Dopen2(id_, norm_path(name).c_str(), H5P_DEFAULT), H5Dclose);
  DIVA_CHECK(ds >= 0, path_, ": cannot open dataset ", name);
  Handle space(H5Dget_space(ds), H5Sclose);
  const int r = H5Sget_simple_extent_ndims(space);
  DIVA_CHECK(r >= 0, path_, ": dataset ", name, " has an unreadable shape");
  std::vector<hsize_t> hd(static_cast<size_t>(r));
  H5Sget_simple_extent_dims(space, hd.data(), nullptr);
  return Dims(hd.begin(), hd.end());
}

template <class T>
std::vector<T> File::read(const std::string& name, const Dims& expect, Dims* got) const {
  const Dims d = dims(name);
  if (!expect.empty()) {
    bool ok = d.size() == expect.size();
    for (size_t i = 0; ok && i < d.size(); ++i) ok = expect[i] < 0 || expect[i] == d[i];
    DIVA_CHECK(ok, path_, ": dataset ", name, " has shape ", dims_str(d), ", expected ",
               dims_str(expect));
  }
  Handle ds(H5Dopen2(id_, norm_path(name).c_str(), H5P_DEFAULT), H5Dclose);
  {
    Handle ftype(H5Dget_type(ds), H5Tclose);
    const H5T_class_t cls = H5Tget_class(ftype);
    DIVA_CHECK(cls == H5T_FLOAT || cls == H5T_INTEGER, path_, ": dataset ", name,
               " is not numeric");
  }
  int64_t n = 1;
  for (int64_t e : d) n *= e;
  std::vector<T> out(static_cast<size_t>(n));
  if (n > 0)
    DIVA_CHECK(H5Dread(ds, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) >= 0, path_,
               ": cannot read dataset ", name, " (truncated or corrupt file?)");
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

std::vector<std::string> File::read_strings(const std::string& name) const {
  const Dims d = dims(name);
  DIVA_CHECK(d.size() == 1, path_, ": string dataset ", name, " must be 1-D, has ", dims_str(d));
  Handle ds(H5Dopen2(id_, norm_path(name).c_str(), H5P_DEFAULT), H5Dclose);
  Handle ftype(H5Dget_type(ds), H5Tclose);
  DIVA_CHECK(H5Tget_class(ftype) == H5T_STRING, path_, ": dataset ", name, " is not strings");
  std::vector<std::string> out;
  if (H5Tis_variable_str(ftype) > 0) {
    Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(type, H5T_VARIABLE);
    H5Tset_cset(type, H5Tget_cset(ftype));
    std::vector<char*> ptrs(size_t(d[0]), nullptr);
    if (d[0])
      DIVA_CHECK(H5Dread(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, ptrs.data()) >= 0, path_,
                 ": cannot read ", name);
    for (char* p : ptrs) out.emplace_back(p ? p : "");
    Handle space(H5Dget_space(ds), H5Sclose);
    if (d[0]) H5Dvlen_reclaim(type, space, H5P_DEFAULT, ptrs.data());
  } else {
    const size_t len = H5Tget_size(ftype);
    std::vector<char> buf(len * size_t(d[0]) + 1, 0);
    if (d[0])
      DIVA_CHECK(H5Dread(ds, ftype, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0, path_,
                 ": cannot read ", name);
    for (int64_t i = 0; i < d[0]; ++i) {
      std::string s(buf.data() + i * len, len);
      s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
      out.push_back(s);
    }
  }
  return out;
}

void File::set_attr(const std::string& obj, const std::string& key, const std::string& value) {
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, std::max<size_t>(1, value.size()));
  H5Tset_cset(type, H5T_CSET_UTF8);
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  std::string buf = value.empty() ? std::string(1, '\0') : value;
  write_attr_raw(id_, path_, obj, key, type, space, buf.data());
}

void File::set_attr(const std::string& obj, const std::string& key, double value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  write_attr_raw(id_, path_, obj, key, H5T_NATIVE_DOUBLE, space, &value);
}

void File::set_attr(const std::string& obj, const std::string& key, int64_t value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  write_attr_raw(id_, path_, obj, key, H5T_NATIVE_INT64, space, &value);
}

void File::set_attr(const std::string& obj, const std::string& key, const std::vector<int64_t>& v) {
  hsize_t n = v.size();
  Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose);
  write_attr_raw(id_, path_, obj, key, H5T_NATIVE_INT64, space, v.data());
}

bool File::has_attr(const std::string& obj, const std::string& key) const {
  if (!exists(obj)) return false;
  Handle o(open_obj(id_, path_, obj), H5Oclose);
  return H5Aexists(o, key.c_str()) > 0;
}

namespace {
struct Attr {
  Handle obj, attr;
  Attr(hid_t file, const std::string& path, const std::string& o, const std::string& key)
      : obj(open_obj(file, path, o), H5Oclose), attr(-1, H5Aclose) {
    DIVA_CHECK(H5Aexists(obj, key.c_str()) > 0, path, ": missing attribute ", key, " on ", o);
    attr.id = H5Aopen(obj, key.c_str(), H5P_DEFAULT);
    DIVA_CHECK(attr.id >= 0, path, ": cannot open attribute ", key, " on ", o);
  }
};
}  // namespace

std::string File::attr_string(const std::string& obj, const std::string& key) const {
  Attr a(id_, path_, obj, key);
  Handle ftype(H5Aget_type(a.attr), H5Tclose);
  DIVA_CHECK(H5Tget_class(ftype) == H5T_STRING, path_, ": attribute ", key, " on ", obj,
             " is not a string");
  if (H5Tis_variable_str(ftype) > 0) {
    char* p = nullptr;
    Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(type, H5T_VARIABLE);
    H5Tset_cset(type, H5Tget_cset(ftype));
    DIVA_CHECK(H5Aread(a.attr, type, &p) >= 0, path_, ": cannot read attribute ", key);
    std::string s = p ? p : "";
    H5free_memory(p);
    return s;
  }
  const size_t len = H5Tget_size(ftype);
  std::string s(len, '\0');
  DIVA_CHECK(H5Aread(a.attr, ftype, s.data()) >= 0, path_, ": cannot read attribute ", key);
  s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
  return s;
}

double File::attr_double(const std::string& obj, const std::string& key) const {
  Attr a(id_, path_, obj, key);
  Handle ftype(H5Aget_type(a.attr), H5Tclose);
  const H5T_class_t cls = H5Tget_class(ftype);
  DIVA_CHECK(cls == H5T_FLOAT || cls == H5T_INTEGER, path_, ": attribute ", key, " on ", obj,
             " is not a number");
  double v = 0;
  DIVA_CHECK(H5Aread(a.attr, H5T_NATIVE_DOUBLE, &v) >= 0, path_, ": cannot read attribute ", key);
  return v;
}

int64_t File::attr_int(const std::string& obj, const std::string& key) const {
  Attr a(id_, path_, obj, key);
  Handle ftype(H5Aget_type(a.attr), H5Tclose);
  DIVA_CHECK(H5Tget_class(ftype) == H5T_INTEGER, path_, ": attribute ", key, " on ", obj,
             " is not an integer");
  int64_t v = 0;
  DIVA_CHECK(H5Aread(a.attr, H5T_NATIVE_INT64, &v) >= 0, path_, ": cannot read attribute ", key);
  return v;
}

std::vector<int64_t> File::attr_ints(const std::string& obj, const std::string& key) const {
  Attr a(id_, path_, obj, key);
  Handle space(H5Aget_space(a.attr), H5Sclose);
  const hssize_t n = H5Sget_simple_extent_npoints(space);
  DIVA_CHECK(n >= 0, path_, ": attribute ", key, " has no readable extent");
  std::vector<int64_t> v(static_cast<size_t>(n));
  if (n) DIVA_CHECK(H5Aread(a.attr, H5T_NATIVE_INT64, v.data()) >= 0, path_,
                    ": cannot read attribute ", key);
  return v;
}

void write_atomically(const std::string& path, const std::function<void(File&)>& write) {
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

}  // namespace diva::h5
